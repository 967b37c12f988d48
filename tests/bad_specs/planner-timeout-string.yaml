# expect: planner.timeout_s: expected a number
# at: 6
name: bad-timeout
suite: blocksworld
environment: logical
planner: {backend: fast-downward, timeout_s: soon}
domain: ground-truth

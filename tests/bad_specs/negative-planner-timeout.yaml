# expect: planner.timeout_s: expected a number of seconds above 0, got -5
# at: 6
name: negative-timeout
suite: blocksworld
environment: logical
planner: {backend: fast-downward, timeout_s: -5}
domain: ground-truth

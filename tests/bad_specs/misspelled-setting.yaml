# expect: planner.timeout: fast-downward has no setting 'timeout' (did you mean "timeout_s"?)
# at: 6
name: misspelled-setting
suite: blocksworld
environment: logical
planner: {backend: fast-downward, timeout: 60}
domain: ground-truth

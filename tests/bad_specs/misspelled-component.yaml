# expect: no planner named 'fast-downwrd' (did you mean "fast-downward"?)
# at: 6
name: misspelled
suite: blocksworld
environment: logical
planner: fast-downwrd
domain: ground-truth

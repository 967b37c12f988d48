# expect: this is not valid YAML
# at: 6
name: broken
suite: blocksworld
environment: logical
  planner: fast-downward
domain: ground-truth

# expect: planner: expected a component name or a mapping with 'backend', not int
# at: 6
name: wrong-type
suite: blocksworld
environment: logical
planner: 5
domain: ground-truth

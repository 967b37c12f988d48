# expect: has no 'NoSuchPlanner'
# at: 6
name: bad-attribute
suite: blocksworld
environment: logical
planner: 'climb_core.errors:NoSuchPlanner'
domain: ground-truth

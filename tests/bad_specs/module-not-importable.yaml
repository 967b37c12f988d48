# expect: cannot import module 'no_such_module'
# at: 6
name: bad-module
suite: blocksworld
environment: logical
planner: {backend: 'no_such_module:Planner'}
domain: ground-truth

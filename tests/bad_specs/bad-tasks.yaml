# expect: tasks: expected 'all' or a list of task ids
# at: 6
name: bad-tasks
suite: blocksworld
environment: logical
tasks: {p01: yes}
domain: ground-truth

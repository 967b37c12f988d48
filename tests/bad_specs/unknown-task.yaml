# expect: has no task 'p99'
name: unknown-task
suite: blocksworld
environment: logical
tasks: [p01, p99]
domain: ground-truth

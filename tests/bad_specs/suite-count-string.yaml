# expect: suite.count: expected an integer
# at: 4
name: suite-count
suite: {backend: blocksworld, count: twenty}
environment: logical
domain: ground-truth

# expect: this is not valid YAML
name: broken
suite: {backend: blocksworld, count: 20
environment: logical
domain: ground-truth

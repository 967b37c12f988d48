# expect: the spec names no suite
name: no-suite
environment: logical
domain: ground-truth

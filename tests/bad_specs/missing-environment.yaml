# expect: the spec names no environment
name: no-environment
suite: blocksworld
domain: ground-truth

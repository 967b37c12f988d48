# expect: climb.max_rollouts: expected an integer of at least 1
# at: 8
name: zero-rollouts
suite: blocksworld
environment: logical
llm: {backend: replay, mode: scripted, replies: [x]}
climb:
  max_rollouts: 0

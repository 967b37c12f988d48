# expect: climb.sandbox_timeout_s: expected a number of seconds above 0
# at: 8
name: zero-sandbox
suite: blocksworld
environment: logical
llm: {backend: replay, mode: scripted, replies: [x]}
climb:
  sandbox_timeout_s: 0

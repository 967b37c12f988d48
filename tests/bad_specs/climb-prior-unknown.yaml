# expect: climb.prior: expected one of slice, whole, got 'sliced' (did you mean "slice"?)
# at: 8
name: prior-unknown
suite: blocksworld
environment: logical
llm: {backend: replay, mode: scripted, replies: [x]}
climb:
  prior: sliced

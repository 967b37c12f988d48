# expect: does not exist
name: missing-cassette
suite: blocksworld
environment: logical
llm: {backend: replay, cassette: no-such-cassette.jsonl}
method: climb

# expect: method climb needs a language model
name: no-llm
suite: blocksworld
environment: logical
method: climb

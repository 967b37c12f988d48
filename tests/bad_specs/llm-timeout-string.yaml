# expect: llm.timeout_s: expected a number
# at: 5
name: llm-timeout
suite: blocksworld
llm: {backend: litellm, model: openai/test, api_base: "http://127.0.0.1:9/v1", timeout_s: fast}
environment: logical

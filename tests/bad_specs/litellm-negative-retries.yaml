# expect: retries must be 0 or more
name: negative-retries
suite: blocksworld
environment: logical
llm: {backend: litellm, model: openai/test, api_base: 'http://127.0.0.1:9/v1', retries: -1}

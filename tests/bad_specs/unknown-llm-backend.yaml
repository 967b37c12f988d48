# expect: llm.backend: no llm backend named 'openai'; installed: litellm, replay
# at: 5
name: unknown-llm
suite: blocksworld
llm: {backend: openai, model: gpt-4o}
environment: logical

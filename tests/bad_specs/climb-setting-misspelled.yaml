# expect: climb.max_rollout: unknown setting (did you mean "max_rollouts"?)
# at: 7
name: misspelled-climb
suite: blocksworld
environment: logical
llm: {backend: replay, mode: scripted, replies: [x]}
climb: {max_rollout: 5}

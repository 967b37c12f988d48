name: lights-climb
suite: {backend: lights, count: 3}
environment: {backend: lights-world, flicker: 2.5}
llm: {backend: litellm, model: gpt-4o-2024-08-06}
method: climb
climb: {store: "{run_dir}/model"}

# The CLIMB loop offline, on three blocksworld tasks.
#
#   climb-cli compose specs/demo-offline.yaml
#
# No language model is reached: every model reply comes from the replay cassette
# specs/fixtures/demo-offline.jsonl, whose replies were written by hand (scripted
# fixtures, labelled so on the console) to show the loop's branches; the cassette
# answers by request, so `climb-cli eval` runs every method on it too.
# The first domain lacks a precondition (picking up needs a clear block), so the plan
# fails in the ground-truth world at step 3; predicate update and plan repair fix the
# domain and restart from the world as it is then; the second rollout solves the task
# and the model is saved. The next two tasks start from the stored model and are
# solved in their first rollout. Read the run with climb-cli model show RUN/model.
name: demo-offline
suite: {backend: blocksworld, count: 20, seed: 0}
environment: logical
planner: {backend: fast-downward, timeout_s: 30}
llm: {backend: replay, cassette: fixtures/demo-offline.jsonl}
method: climb
tasks: [p01, p02, p03]
climb:
  max_rollouts: 5
  continual: true
  store: "{run_dir}/model"

# The stored world model as a library, offline in PyBullet: the slice a task needs, the
# union the store keeps, and grounding functions kept once verified.
#
#   climb-cli compose specs/demo-prior-offline.yaml
#
# Pyramid 3 is solved first; its model (pickup, putdown, stack, unstack, place_to_right_of
# and the pyramid-only stack_on_two) is saved, each grounding function confirmed after
# each of the plan's four actions. Line NS is shown only the slice it needs: the console
# says "model sliced: left out actions place_to_right_of, stack_on_two; ...". The reply
# adds place_behind and describes clear anew; clear's function is verified, so it is kept
# and the grounding module is asked only for behind. The saved version is the union (read
# it with climb-cli model show RUN/model: stack_on_two is still there), replayed against
# Pyramid 3's trace (climb-cli model check RUN/model). The refusal of a version that
# forgets an earlier task is shown in tests/test_traces.py.
# No language model is reached: the replies come from fixtures/demo-prior-offline.jsonl,
# written by hand (scripted fixtures, labelled so on the console); rebuild it with
# python specs/fixtures/build_prior_cassette.py after changing a prompt.
name: demo-prior-offline
suite: {backend: blocksworld-pp, seed: 0}
environment: {backend: pybullet, frames: false}
skills: panda
perception: ground-truth
planner: {backend: fast-downward, timeout_s: 30}
llm: {backend: replay, cassette: fixtures/demo-prior-offline.jsonl}
method: climb
tasks: [pyramid-3, line-ns]
climb:
  max_rollouts: 2
  continual: true
  store: "{run_dir}/model"

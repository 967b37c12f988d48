# Known-domain mode: the ground-truth blocksworld domain, no language model.
# Plans each of the suite's 20 tasks with Fast Downward, checks the plan with
# unified-planning's validator and executes it in the ground-truth logical world.
#   climb-cli compose specs/blocksworld-known.yaml
#   climb-cli compose specs/blocksworld-known.yaml --set planner.backend=pyperplan
name: blocksworld-known
suite: {backend: blocksworld, count: 20, seed: 0}
environment: logical
planner: {backend: fast-downward, timeout_s: 60}
validator: up
perception: ground-truth
domain: ground-truth
tasks: all

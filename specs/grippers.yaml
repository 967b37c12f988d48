# CLIMB with a real language model on the grippers suite (the paper's setting).
#
#   export OPENAI_API_KEY=...          # or any provider litellm knows
#   export CLIMB_MODEL=gpt-4o-2024-08-06   # the default when unset
#   climb-cli compose specs/grippers.yaml
#
# Any OpenAI-compatible server works too:
#   climb-cli compose specs/grippers.yaml --set llm.model=openai/NAME --set llm.api_base=http://127.0.0.1:8000/v1
# Without a key the run stops at once, saying what to set.
name: grippers
suite: {backend: grippers, count: 20, seed: 0}
environment: logical
planner: {backend: fast-downward, timeout_s: 60}
llm: {backend: litellm, temperature: 0, timeout_s: 120, retries: 3}
method: climb
tasks: all
climb:
  max_rollouts: 5          # few-shot; 1 is the paper's zero-shot setting
  continual: true
  store: runs/models/grippers

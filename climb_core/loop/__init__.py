"""The CLIMB loop and its language-model modules, each beside its prompt in ``prompts/``.

- ``climb``: the loop itself: build a world model, plan, execute, find the discrepancy,
  invent predicates, repair, keep what was learned;
- ``language_modules``: domain & problem generation, predicate update, predicate grounding,
  plan repair, and the LLM-Plan module, each rendering its template from ``prompts/``;
- ``prompt_state``: the perceived state as prompts show it;
- ``grounding``: from a perceived state to the world model's atoms, through the sandbox;
- ``execution``: one rollout's acting half;
- ``perception``: the core's ``ground-truth`` perception;
- ``methods``, ``llm_plan``, ``grounding_experiment``: the core's methods;
- ``mutations``: broken replies and PDDL for every module's parser (fuzz tests, benchmark).
"""

"""Talking to language models: the per-task session, the replay backend, reading replies.

- ``session``: budgets, logs and asking again during one task;
- ``replay_backend``: the ``replay`` backend (CLIMB without network or keys);
- ``replies``: finding PDDL, JSON, Python functions and plans in what a model wrote;
- ``cache``: a disk cache of exchanges, keyed by the full request;
- ``cost``: what calls cost, from litellm's offline cost map.
"""

"""The world-model store: versioned world models on disk and the traces of solved tasks.

- ``model_store``: one directory per world model, every version kept, saved atomically;
- ``traces``: replaying a world model against the traces of tasks it (or an earlier
  version) solved.
"""

"""The world-model store: versioned world models on disk and the traces of solved tasks.

- ``model_store``: one directory per world model, every version kept, saved atomically;
- ``prior``: the stored model as the prior of a new task: the slice relevant to it, and
  the union kept after it;
- ``traces``: replaying a world model against the traces of tasks it (or an earlier
  version) solved.
"""

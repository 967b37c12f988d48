"""Ground-truth logical worlds for CLIMB.

The ``logical`` environment simulates a task's ground-truth PDDL with unified-planning;
the ``blocksworld``, ``grippers`` and ``heavy`` suites generate seeded tasks for it, and
``pddl-folder`` reads a benchmark folder (``domain.pddl``, ``domain.nl``, ``pNN.pddl``,
``pNN.nl``). Each suite has a skill library of the same name; ``pddl-actions`` derives
one from any PDDL domain.
"""

"""PDDL: parsing through unified-planning, checks on model-written PDDL, planning, validation.

- ``parsing``: domains, problems and plans with located errors, and simulation;
- ``checks``: what is wrong with model-written PDDL, said so the model can fix it;
- ``planning``: requirement checks and solving through unified-planning;
- ``diagnosis``: why a problem has no plan (relaxed reachability), said for plan repair;
- ``plan_validator``: the core's ``up`` plan validator.
"""

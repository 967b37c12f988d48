"""Evaluation: sweeps of methods x suites x tasks x repeats, their metrics and reports.

- ``sweep``: running a sweep on one machine (or on Ray), resumable;
- ``fingerprint``: what decides a unit's outcome, digested, so resume reuses only its own;
- ``ray_executor``: the Ray executor;
- ``metrics``: success rates with intervals, and what tasks cost;
- ``report``: the paper's tables and figures from a sweep's results.
"""

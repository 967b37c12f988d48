"""CLIMB: language-guided continual learning for task planning with iterative model building.

The public surface of the core: the hook marker plugins use, composing a system from a
spec, and the value types. Heavy modules load on first use.
"""

from __future__ import annotations

import pluggy

#: The marker plugins put on their hook implementations: ``@climb_core.hookimpl``.
hookimpl = pluggy.HookimplMarker("climb")

__all__ = ["hookimpl", "compose", "load_spec", "System"]


def __getattr__(name: str):
    # compose and the spec pull in YAML and the loop; keep `import climb_core` light.
    if name in ("compose", "System"):
        from climb_core.system import compose

        return getattr(compose, name)
    if name == "load_spec":
        from climb_core.system.spec import load_spec

        return load_spec
    if name == "__version__":
        import importlib.metadata

        return importlib.metadata.version("climb-core")
    raise AttributeError(f"module 'climb_core' has no attribute {name!r}")

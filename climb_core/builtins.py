"""The core's own components and methods, registered through the same hooks as any
plugin's.

Factories are named by import path and imported only when a component is built, so
listing plugins never imports unified-planning; the method classes are cheap to
import (they import the loop when a task runs).
"""

from __future__ import annotations

from climb_core import hookimpl


def _lazy(path: str, doc: str):
    """A factory that imports ``module:attr`` only when called."""

    def factory(**settings):
        import importlib

        module, _, attr = path.partition(":")
        return getattr(importlib.import_module(module), attr)(**settings)

    factory.__doc__ = doc
    factory.target = path  # read by compose to check settings against the real class
    return factory


@hookimpl
def register_validators(register):
    register(_lazy("climb_core.pddl.plan_validator:UPValidator", "unified-planning's sequential plan validator."), name="up")


@hookimpl
def register_llm_backends(register):
    register(_lazy("climb_core.llm.replay_backend:ReplayBackend", "Replays recorded or scripted exchanges from a cassette."), name="replay")


@hookimpl
def register_perception(register):
    register(_lazy("climb_core.loop.perception:GroundTruthPerception", "The environment's own state, as perceived."), name="ground-truth")


@hookimpl
def register_methods(register):
    from climb_core.loop.methods import Climb, KnownDomain, LLMPlan

    # In the order of the paper's Table I columns (evaluation variants keep it).
    register(KnownDomain, name="known-domain")
    register(LLMPlan, name="llm-plan")
    register(Climb, name="climb")
    from climb_core.loop.grounding_experiment import GroundingExperiment

    register(GroundingExperiment, name="grounding")

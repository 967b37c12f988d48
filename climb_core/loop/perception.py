"""The core's ``ground-truth`` perception: the world's state as the world reports it."""

from __future__ import annotations

from typing import Any, Mapping

import attrs

from climb_core.types import Observation


@attrs.define
class GroundTruthPerception:
    """Perceives exactly the state the environment puts in its observation.

    Use it with simulators (their state is exact) and logical worlds; a camera-based
    perception component replaces it for real robots.
    """

    def perceive(self, observation: Observation) -> Mapping[str, Any]:
        """The observation's own state dict."""
        return dict(observation.state)

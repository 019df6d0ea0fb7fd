"""The interface of a perception source: observations in, keypoints (with ages) out."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import TaskGraph


class Perception(ABC):
    """Turns a world's raw observation into the keypoints the planner uses."""

    name: str = ""
    needs_frames: bool = False
    """Whether the source reads camera frames (a world with ``cameras: null`` then renders)."""

    def reset(self, task: TaskGraph) -> None:  # noqa: B027 - optional hook
        """Start a new episode."""

    @abstractmethod
    def observe(self, obs: Observation) -> Observation:
        """Return the observation with ``keypoints`` (and ``keypoint_age``) estimated."""

    def summary(self) -> dict[str, Any]:
        """What the source measured over the episode (into ``metrics.json``); none by default."""
        return {}

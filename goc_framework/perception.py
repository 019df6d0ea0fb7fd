"""Perception sources: observations in, keypoints (with ages) out."""

from __future__ import annotations

from abc import ABC, abstractmethod

from goc_framework.graph import TaskGraph
from goc_framework.world import Observation


class Perception(ABC):
    """Turns a world's raw observation into the keypoints the planner uses."""

    name: str = ""

    def reset(self, task: TaskGraph) -> None:  # noqa: B027 - optional hook
        """Start a new episode."""

    @abstractmethod
    def observe(self, obs: Observation) -> Observation:
        """Return the observation with ``keypoints`` (and ``keypoint_age``) estimated."""


class GroundTruth(Perception):
    """The world's own keypoints (the reference source)."""

    name = "ground_truth"

    def observe(self, obs: Observation) -> Observation:
        """Pass the simulator's keypoints through with age 0."""
        obs.keypoint_age = dict.fromkeys(obs.keypoints, 0.0)
        return obs

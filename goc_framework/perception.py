"""Perception sources: observations in, keypoints (with ages and confidences) out."""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections import deque
from typing import Any

import numpy as np

from goc_framework.errors import ConfigError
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

    def summary(self) -> dict[str, Any]:
        """What the source measured over the episode (into ``metrics.json``); none by default."""
        return {}


class GroundTruth(Perception):
    """The world's own keypoints (the reference source)."""

    name = "ground_truth"

    def observe(self, obs: Observation) -> Observation:
        """Pass the simulator's keypoints through with age 0."""
        obs.keypoint_age = dict.fromkeys(obs.keypoints, 0.0)
        return obs


class Degraded(Perception):
    """Ground truth made worse, for robustness studies: noise, latency and dropout.

    Object keypoints (``{object: ...}``) are delivered ``latency`` seconds late, with
    Gaussian noise of standard deviation ``noise`` per axis, and each is missing from a frame
    with probability ``dropout`` (a missing keypoint is simply not in the observation; the
    planner holds its last estimate and its age grows). Fixed keypoints are known exactly.
    Delivered keypoints get their true age (``latency`` once the episode is older than
    that; the first frames are delivered as soon as they exist) and confidence 1.

    Args:
        noise: Standard deviation of the position noise [m].
        latency: Delay of every estimate [s] (the newest frame at least this old).
        dropout: Probability that a keypoint is missing from a frame.
        seed: Seed of the noise and dropout draws (reset per episode).

    Raises:
        ConfigError: A negative value, or ``dropout`` outside ``[0, 1]``.
    """

    name = "degraded"

    def __init__(
        self, noise: float = 0.0, latency: float = 0.0, dropout: float = 0.0, seed: int = 0
    ) -> None:
        for key, value in (("noise", noise), ("latency", latency), ("dropout", dropout)):
            if not float(value) >= 0.0:
                raise ConfigError(f"perception.{key} must be >= 0, got {value}")
        if float(dropout) > 1.0:
            raise ConfigError(f"perception.dropout must be in [0, 1], got {dropout}")
        self.noise, self.latency, self.dropout = float(noise), float(latency), float(dropout)
        self.seed = int(seed)
        self.reset(None)

    def reset(self, task: TaskGraph | None) -> None:
        """Start a new episode (fresh delay line and random draws)."""
        self.rng = np.random.default_rng(self.seed)
        self.fixed = (
            set()
            if task is None
            else {k for k, spec in task.keypoints.items() if spec.object is None}
        )
        self.queue: deque[tuple[float, dict[str, np.ndarray]]] = deque()

    def observe(self, obs: Observation) -> Observation:
        """The delayed, noisy, thinned keypoints of ``obs`` (see the class docstring)."""
        self.queue.append((obs.t, {k: np.asarray(p, float) for k, p in obs.keypoints.items()}))
        while len(self.queue) > 1 and obs.t - self.queue[1][0] >= self.latency - 1e-9:
            self.queue.popleft()
        stamp, frame = self.queue[0]  # the newest frame >= latency old (at first: the first)
        out: dict[str, np.ndarray] = {}
        for k, p in frame.items():
            if k in self.fixed:
                out[k] = p.copy()
            elif self.rng.random() >= self.dropout:
                out[k] = p + self.rng.normal(0.0, self.noise, size=p.shape)
        out.update(
            {k: np.asarray(obs.keypoints[k], float) for k in self.fixed if k in obs.keypoints}
        )
        age = obs.t - stamp
        return dataclasses.replace(
            obs,
            keypoints=out,
            keypoint_age={k: (0.0 if k in self.fixed else age) for k in out},
            keypoint_confidence=dict.fromkeys(out, 1.0),
        )

"""The built-in perception sources that need no camera: ground truth, and any source degraded."""

from __future__ import annotations

import dataclasses
from collections import deque
from typing import Any

import numpy as np

from goc_framework.errors import ConfigError, ParameterError, PluginError, choices
from goc_framework.interfaces.options import integer_param, real_param
from goc_framework.interfaces.perception import Perception
from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import TaskGraph


class GroundTruth(Perception):
    """The world's own keypoints (the reference source)."""

    name = "ground_truth"

    def observe(self, obs: Observation) -> Observation:
        """Pass the simulator's keypoints through with age 0."""
        obs.keypoint_age = dict.fromkeys(obs.keypoints, 0.0)
        return obs


class Degraded(Perception):
    """Another source made worse, for robustness studies: noise, latency, dropout.

    The keypoints of ``source`` (``ground_truth`` by default; ``rgbd``, ...) are delivered
    ``latency`` seconds late, object keypoints (``{object: ...}``) with Gaussian noise of
    standard deviation ``noise`` per axis; each object keypoint is missing from a frame with
    probability ``dropout``, and a whole frame is lost with probability ``frame_dropout``
    (the first frame is delivered whole). A missing keypoint is simply not in the
    observation: the planner holds its last estimate and its age grows. Fixed keypoints are
    known exactly. Delivered keypoints get their true age (``latency`` once the episode is
    older than that; the first frames are delivered as soon as they exist).

    Args:
        noise: Standard deviation of the position noise [m], a finite number >= 0.
        latency: Delay of every estimate [s] (the newest frame at least this old), a finite
            number >= 0.
        dropout: Probability that a keypoint is missing from a frame, in ``[0, 1]``.
        frame_dropout: Probability that a whole frame is missing, in ``[0, 1]``.
        seed: Seed of the noise and dropout draws (reset per episode), an integer >= 0.
        source: The perception source made worse (a registered name other than
            ``degraded``).
        source_params: That source's parameters (``{segmenter: color}`` for ``rgbd``);
            ``None``: its defaults.

    Raises:
        ParameterError: A value of the wrong type or out of its range, or an unknown or
            recursive ``source``, naming the parameter
            (:func:`goc_framework.registry.create` names it ``perception.noise``, ...).
    """

    name = "degraded"

    def __init__(
        self,
        noise: float = 0.0,
        latency: float = 0.0,
        dropout: float = 0.0,
        frame_dropout: float = 0.0,
        seed: int = 0,
        source: str = "ground_truth",
        source_params: dict[str, Any] | None = None,
    ) -> None:
        self.noise = real_param("noise", noise, low=0.0)
        self.latency = real_param("latency", latency, low=0.0)
        self.dropout = real_param("dropout", dropout, low=0.0, high=1.0)
        self.frame_dropout = real_param("frame_dropout", frame_dropout, low=0.0, high=1.0)
        self.seed = integer_param("seed", seed, low=0)
        self.inner: Perception = _inner_source(source, self.name, source_params)
        self.needs_frames = self.inner.needs_frames
        self.reset(None)

    def reset(self, task: TaskGraph | None) -> None:
        """Start a new episode (fresh delay line and random draws)."""
        self.rng = np.random.default_rng(self.seed)
        self.fixed = (
            set()
            if task is None
            else {k for k, spec in task.keypoints.items() if spec.object is None}
        )
        self.queue: deque[tuple[float, dict[str, np.ndarray], dict[str, float]]] = deque()
        self.frames, self.lost = 0, 0
        if task is not None:
            self.inner.reset(task)

    def observe(self, obs: Observation) -> Observation:
        """The delayed, noisy, thinned keypoints of the source (see the class docstring)."""
        seen = self.inner.observe(obs)
        self.frames += 1
        kps = {k: np.asarray(p, float) for k, p in seen.keypoints.items()}
        lost = self.frames > 1 and self.rng.random() < self.frame_dropout
        self.lost += lost
        self.queue.append((obs.t, {} if lost else kps, dict(seen.keypoint_age)))
        while len(self.queue) > 1 and obs.t - self.queue[1][0] >= self.latency - 1e-9:
            self.queue.popleft()
        stamp, frame, ages = self.queue[0]  # the newest frame >= latency old (at first: the first)
        out: dict[str, np.ndarray] = {}
        first = self.frames == 1  # the planner starts from a whole first frame
        for k, p in frame.items():
            if k not in self.fixed and (self.rng.random() >= self.dropout or first):
                out[k] = p + self.rng.normal(0.0, self.noise, size=p.shape)
        out.update(
            {k: np.asarray(obs.keypoints[k], float) for k in self.fixed if k in obs.keypoints}
        )
        age = {k: 0.0 if k in self.fixed else obs.t - stamp + ages.get(k, 0.0) for k in out}
        return dataclasses.replace(
            seen,
            keypoints=out,
            keypoint_age=age,
            keypoint_confidence={k: seen.keypoint_confidence.get(k, 1.0) for k in out},
        )

    def summary(self) -> dict[str, Any]:
        """The wrapped source's summary, and how many frames were lost (``frames_lost``)."""
        return {**self.inner.summary(), "frames": self.frames, "frames_lost": self.lost}


def _inner_source(source: object, wrapper: str, params: dict[str, Any] | None = None) -> Perception:
    """The perception source ``source`` names, built with ``params``, for ``wrapper``.

    Raises:
        ParameterError: ``source`` is not the name of a registered source, names
            ``wrapper`` itself, or fails to load (the message lists the valid sources);
            ``source_params`` that the source refuses (the message names them).
    """
    from goc_framework import registry

    valid = sorted(set(registry.available("perception")) - {wrapper})
    if source == wrapper:
        raise ParameterError(
            "source", f"={wrapper} would wrap itself; name another source: {choices(valid)}"
        )
    if not isinstance(source, str) or source not in valid:
        raise ParameterError("source", f"={source!r}; valid: {choices(valid)}")
    if params is not None and not isinstance(params, dict):
        raise ParameterError("source_params", f" must be a mapping, got {params!r}")
    try:
        inner: Perception = registry.create("perception", source, **dict(params or {}))
    except PluginError as exc:
        raise ParameterError("source", f"={source!r} cannot be used: {exc}") from None
    except ConfigError as exc:
        raise ParameterError("source_params", f" of {source!r}: {exc}") from None
    return inner

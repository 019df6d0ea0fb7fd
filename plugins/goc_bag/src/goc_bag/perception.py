"""``perception=replay``: a recorded bag through another perception source.

Selecting it also selects the replay world (``env=replay``, see :mod:`goc_bag.world`); the
source named by ``replay.perception`` (``rgbd``, ``klt``, ``ground_truth``, ...) turns the
recorded frames into keypoints, and every estimate is handed back to the world
(``frames["replay_sink"]``) for its verdict on the final keypoints.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from goc_bag.world import SINK, SOURCE
from goc_framework import registry
from goc_framework.errors import ConfigError, GocError
from goc_framework.interfaces.perception import Perception
from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import TaskGraph


class ReplayPerception(Perception):
    """Runs ``source`` on the replayed observations (see the module docstring).

    Args:
        source: The registered perception source to run.
        params: Its parameters.

    Raises:
        ConfigError: ``source`` is ``replay`` itself, unknown, or takes other parameters.
    """

    name = "replay"

    def __init__(self, source: str = "rgbd", params: dict[str, Any] | None = None) -> None:
        if source == self.name:
            raise ConfigError("replay.perception=replay would wrap itself; name a source (rgbd)")
        self.source = source
        self.inner: Perception = registry.create("perception", source, **dict(params or {}))

    def reset(self, task: TaskGraph) -> None:
        """Start an episode."""
        self.inner.reset(task)

    def observe(self, obs: Observation) -> Observation:
        """The inner source's estimates (also handed to the replay world).

        Raises:
            GocError: The inner source cannot use the recorded frames (``rgbd`` on a bag
                without segmentation, say: its message names the camera).
        """
        frames = dict(obs.frames or {})
        sink = frames.pop(SINK, None)
        source = frames.pop(SOURCE, None)
        try:
            seen = self.inner.observe(dataclasses.replace(obs, frames=frames))
        except GocError as exc:
            blind = _blind_cameras(frames)
            if not blind:
                raise
            raise GocError(
                f"{source or 'the bag'}: at t={obs.t:.3f} s: {exc} (the depth frame of camera(s) "
                f"{blind} has no valid pixel: every one NaN, inf, 0 or negative)"
            ) from None
        if sink is not None:
            sink(seen.keypoints)
        return seen

    def summary(self) -> dict[str, Any]:
        """The inner source's summary, with its name."""
        return {"source": self.source, **self.inner.summary()}


def _blind_cameras(frames: dict[str, Any]) -> list[str]:
    """The cameras whose depth frame has no valid pixel (all NaN, inf, 0 or negative)."""
    cams = frames.get("cameras") or {}
    return sorted(n for n, c in cams.items() if not (np.asarray(c.get("depth"), float) > 0).any())

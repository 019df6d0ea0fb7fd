"""The kinematic world's own RGB-D camera (``env.cameras=true``), as the bag tests use it.

One 96 x 96 camera named ``top``; depths optionally rounded to whole millimetres, as a
RealSense delivers them (the recorder then writes lossless 16UC1 depth images).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from goc_framework import registry
from goc_framework.interfaces.world import Command, Evaluation, Observation, World

SIZE = 96
"""Image width and height [px]."""


class CameraWorld(World):
    """The kinematic world with one camera; frames exactly as the world renders them.

    Args:
        quantise_mm: Round depths to whole millimetres.
    """

    name = "kinematic_camera"

    def __init__(self, quantise_mm: bool = True) -> None:
        self.world = registry.create("env", "kinematic", cameras=True, camera_size=SIZE)
        self.quantise_mm = quantise_mm
        self.control_dt = self.world.control_dt

    def reset(self, task: Any, seed: int) -> Observation:
        return self._frames(self.world.reset(task, seed))

    def step(self, command: Command) -> Observation:
        return self._frames(self.world.step(command))

    def _frames(self, obs: Observation) -> Observation:
        cams = obs.frames["cameras"]
        (cam,) = cams.values()
        cam = dict(cam)
        if self.quantise_mm:
            cam["depth"] = np.round(np.asarray(cam["depth"], float) * 1e3) * 1e-3
        obs.frames = {**obs.frames, "cameras": {"top": cam}}
        return obs

    def evaluate(self) -> Evaluation:
        return self.world.evaluate()

    def disturb(self, kind: str, **params: Any) -> dict[str, Any]:
        return self.world.disturb(kind, **params)

    @property
    def margins(self) -> dict[str, float]:
        return self.world.margins

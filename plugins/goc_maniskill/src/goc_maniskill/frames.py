"""ManiSkill camera observations as the framework's ``Observation.frames``.

``frames = {"cameras": {NAME: {"rgb", "depth", "segmentation", "intrinsic", "extrinsic"}},
"objects": {OBJECT: {"id", "half", "color"}}}``: ``rgb`` ``(H, W, 3)`` uint8, ``depth`` ``(H, W)``
[m] (0 = no return), ``segmentation`` ``(H, W)`` int (an object's pixels carry its ``id``),
``intrinsic`` ``K`` ``(3, 3)`` and ``extrinsic`` ``[R | t]`` ``(3, 4)`` (world -> camera,
OpenCV axes: ``x`` right, ``y`` down, ``z`` forward), ``half`` the object's half extents
[m] and ``color`` its ``(r, g, b)`` in ``[0, 1]`` when the scene knows them (a scene built
from the task; ManiSkill's own env ids know neither: ``perception.colors`` gives colours).
"""

from __future__ import annotations

from typing import Any

import numpy as np

MM = 1e-3


def _np(value: Any) -> np.ndarray:
    return np.asarray(value.cpu() if hasattr(value, "cpu") else value)


def frames(obs: Any, objects: dict[str, Any], specs: list[Any]) -> dict[str, Any]:
    """Convert a ManiSkill ``rgb+depth+segmentation`` observation (batch of one)."""
    halves = {s.name: np.asarray(s.half, float) for s in specs}
    colors = {s.name: s.color for s in specs}
    cams = {}
    for name, data in obs["sensor_data"].items():
        param = obs["sensor_param"][name]
        cams[name] = {
            "rgb": _np(data["rgb"])[0],
            "depth": _np(data["depth"])[0, ..., 0].astype(float) * MM,
            "segmentation": _np(data["segmentation"])[0, ..., 0].astype(int),
            "intrinsic": _np(param["intrinsic_cv"])[0].astype(float),
            "extrinsic": _np(param["extrinsic_cv"])[0].astype(float),
        }
    ids = {}
    for name, actor in objects.items():
        scene_id = _np(actor.per_scene_id).reshape(-1)
        ids[name] = {"id": int(scene_id[0]), "half": halves.get(name), "color": colors.get(name)}
    return {"cameras": cams, "objects": ids}

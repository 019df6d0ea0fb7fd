"""What a recording shows of the world: the table, the bodies and the grippers.

Everything is read from what every world gives: the task's ``scene.objects`` (sizes and
colours), the camera frames' object table (``frames["objects"][NAME]["half"]``, where the
world renders) and the world's own observation (true keypoints and gripper states). A body
is drawn where its centre keypoint truly is; a body without one (no keypoint of its centre,
or a world that does not know it) is not drawn.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from goc_framework.errors import ConfigError
from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import TaskGraph
from goc_framework.model.scene import parse_objects

GRIPPER_HALF = np.array([0.012, 0.045, 0.02])
"""Half extents of the box drawn for a gripper [m] (fingers across ``y``)."""
OPEN_RGB = (60, 180, 75)
"""Colour of an open gripper."""
CLOSED_RGB = (230, 25, 75)
"""Colour of a closed gripper."""
TABLE_HALF = (0.8, 0.8, 0.01)
"""Half extents of the table slab drawn below ``table_height`` [m]."""
TABLE_RGB = (178, 164, 140)
"""Colour of the table."""
DEFAULT_HALF = 0.02
"""Half extent of a body whose size nothing gives [m]."""


@dataclass(frozen=True)
class Body:
    """A body drawn as a box.

    Attributes:
        name: The object's name.
        keypoint: The keypoint at its centre (where it is drawn).
        half: ``(3,)`` half extents [m].
        rgb: Colour, ``0-255``.
    """

    name: str
    keypoint: str
    half: np.ndarray
    rgb: tuple[int, int, int]


def centre_keypoints(task: TaskGraph) -> dict[str, str]:
    """Object name -> the keypoint at its centre (no offset, no cloth corner)."""
    out: dict[str, str] = {}
    for name, spec in task.keypoints.items():
        if spec.object is not None and spec.offset is None and spec.corner is None:
            out.setdefault(spec.object, name)
    return out


def _specs(task: TaskGraph) -> dict[str, Any]:
    """The task's ``scene.objects`` as specs by name (none when it has no such scene)."""
    objects = (task.scene or {}).get("objects")
    if not objects:
        return {}
    try:
        return {s.name: s for s in parse_objects(objects)}
    except ConfigError:  # the world refused it already, or it is another world's scene
        return {}


def _rgb(color: Any, index: int) -> tuple[int, int, int]:
    if color is None:
        palette = ((220, 40, 40), (40, 160, 60), (40, 80, 220), (230, 180, 30), (150, 60, 200))
        return palette[index % len(palette)]
    c = np.clip(np.asarray(color, float)[:3], 0.0, 1.0)
    return int(255 * c[0]), int(255 * c[1]), int(255 * c[2])


def bodies(task: TaskGraph, frames: Mapping[str, Any]) -> list[Body]:
    """The bodies to draw: every object with a centre keypoint.

    Args:
        task: The task (its ``scene.objects`` give sizes and colours).
        frames: The first observation's frames (their object table gives sizes where the
            task has none: ManiSkill's own scenes).
    """
    specs, table = _specs(task), frames.get("objects", {}) if frames else {}
    out = []
    for i, (name, kp) in enumerate(centre_keypoints(task).items()):
        half: Any = None
        if isinstance(table.get(name), Mapping):
            half = table[name].get("half")
        if half is None and name in specs:
            half = specs[name].half
        if half is None:
            half = np.full(3, DEFAULT_HALF)
        color = getattr(specs.get(name), "color", None)
        out.append(Body(name, kp, np.asarray(half, float).reshape(3), _rgb(color, i)))
    return out


def gripper_boxes(obs: Observation) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int, int]]]:
    """Centres ``(M, 3)``, half sizes ``(M, 3)`` and colours of the grippers."""
    q = np.asarray(obs.q, float)
    closed = np.asarray(obs.gripper_closed, bool).reshape(-1)
    centres = q[:, :3] + np.array([0.0, 0.0, GRIPPER_HALF[2]])
    halves = np.repeat(GRIPPER_HALF[None], len(q), axis=0)
    colors = [CLOSED_RGB if c else OPEN_RGB for c in closed]
    return centres, halves, colors


def table_height(world: Any) -> float:
    """The world's table height [m] (``table_height`` where it has one, else 0)."""
    value = getattr(world, "table_height", 0.0)
    return float(value) if isinstance(value, int | float) and np.isfinite(value) else 0.0

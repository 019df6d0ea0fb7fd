"""The kinematic world seen by cameras: camera placement and ``Observation.frames``.

``frames = {"cameras": {NAME: {"rgb", "depth", "segmentation", "intrinsic", "extrinsic"}},
"objects": {OBJECT: {"id", "half", "color"}}}`` in the format of every camera world (see
``goc_maniskill.frames``); a cloth's ``half`` is ``None`` (and it has no ``color``: its
texture is a checker board); a body's ``color`` is ``(r, g, b)`` in ``[0, 1]``, the task
file's ``scene.objects.NAME.color`` or the palette's default for its place. Segmentation
ids: 0 nothing, 1 the table, ``2 .. M + 1`` the grippers, then the scene's objects in order
(boxes, cloths).

Cameras look at the table centre from above its edges: ``front`` from ``-x``, ``back``
from ``+x`` (the agents of the built-in tasks sit at ``+-y``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from goc_framework.errors import ConfigError
from goc_kinematic.render import (
    Box,
    Camera,
    Mesh,
    box_rotation,
    checker_texture,
    grid_mesh,
    intrinsic,
    look_at,
    render,
)
from goc_kinematic.state import State

EYES = {"front": (-0.55, 0.0, 0.62), "back": (0.55, 0.0, 0.62)}
"""Camera name -> position [m] (each looks at the table centre)."""
FOV_Y = np.deg2rad(40.0)
"""Vertical field of view [rad]."""
GRIPPER_HALF = np.array([0.012, 0.02, 0.025])
"""Half extents of a gripper's box [m]."""
GRIPPER_LIFT = 0.006
"""Gap between the grasp point and the bottom of the gripper's box [m]."""
GRIPPER_RGB = (60, 60, 70)
GREY = (0.5, 0.5, 0.5)
"""Colour of a body without one (``Body.color`` ``None``: built outside a task file)."""


def rgb8(color: tuple[float, float, float] | None) -> tuple[int, int, int]:
    """``(r, g, b)`` in ``[0, 1]`` (``None``: :data:`GREY`) as 8-bit channels."""
    r, g, b = (round(255 * float(c)) for c in (color or GREY))
    return (r, g, b)


def make_cameras(size: int, count: int, table_height: float) -> list[Camera]:
    """``count`` (1 or 2) square ``size x size`` cameras looking at the table centre.

    Raises:
        ConfigError: ``count`` is not 1 or 2, or ``size`` is below 16.
    """
    if count not in (1, 2):
        raise ConfigError(f"env.num_cameras must be 1 or 2 ({', '.join(EYES)}), got {count!r}")
    if size < 16:
        raise ConfigError(f"env.camera_size must be >= 16 [px], got {size!r}")
    target = np.array([0.0, 0.0, table_height])
    k = intrinsic(size, size, FOV_Y)
    return [
        Camera(name, k, look_at(np.array(eye) + target, target), size, size)
        for name, eye in list(EYES.items())[:count]
    ]


class SceneView:
    """Renders a world state; fixed ids and textures per episode.

    Args:
        cameras: The cameras.
        state: The state at reset (names and kinds of its objects).
        seed: Seed of the cloth textures.
    """

    def __init__(self, cameras: list[Camera], state: State, seed: int) -> None:
        self.cameras = cameras
        m = state.q.shape[0]
        names = [*state.bodies, *state.cloths]
        self.ids = {n: 2 + m + i for i, n in enumerate(names)}
        self.textures = {n: checker_texture(seed + i) for i, n in enumerate(state.cloths)}
        self.meshes = {n: grid_mesh(*c.spec.resolution) for n, c in state.cloths.items()}

    def frames(self, state: State) -> dict[str, Any]:
        """Every camera's frame of ``state`` and the object ids (module docstring)."""
        boxes = [
            Box(
                b.centre.copy(),
                b.half,
                box_rotation(b.tilt),
                self.ids[n],
                rgb8(b.color),
            )
            for n, b in state.bodies.items()
        ]
        for j, q in enumerate(state.q):
            centre = q[:3] + np.array([0.0, 0.0, GRIPPER_LIFT + GRIPPER_HALF[2]])
            boxes.append(Box(centre, GRIPPER_HALF, np.eye(3), 2 + j, GRIPPER_RGB))
        meshes = []
        for n, c in state.cloths.items():
            tris, uv = self.meshes[n]
            meshes.append(Mesh(c.x, tris, uv, self.textures[n], self.ids[n]))
        cams = {cam.name: render(cam, boxes, meshes, state.table_height) for cam in self.cameras}
        objects: dict[str, dict[str, Any]] = {
            n: {"id": self.ids[n], "half": b.half.copy(), "color": b.color or GREY}
            for n, b in state.bodies.items()
        }
        objects.update({n: {"id": self.ids[n], "half": None} for n in state.cloths})
        return {"cameras": cams, "objects": objects}

"""A synthetic RGB-D scene whose renderer is the oracle of the perception and segmenter suites.

Three coloured boxes on a grey table (``z = 0``), seen by two pinhole cameras (OpenCV
convention: ``x`` right, ``y`` down, ``z`` forward; pixel centres at ``+0.5``). Every pixel's
ray is intersected with the table plane and with each box (slab method): the nearest hit
gives its depth (along the camera's ``z``), its segmentation id (0: table or nothing) and
its colour, Lambert-shaded by the face's normal. The frames have the layout
``perception=rgbd`` reads (:class:`~goc_framework.perception.rgbd.RgbdPerception`); the
true masks and centres come from the same geometry.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import TaskGraph
from goc_framework.model.task_file import load_task
from goc_framework.perception.segmenters.base import ObjectInfo

TABLE_RGB = (0.55, 0.53, 0.5)
LIGHT = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
SIZE = (160, 120)
"""Image width and height [px]."""
FOCAL = 170.0
"""Focal length of both cameras [px]."""


@dataclass(frozen=True)
class Box:
    """An axis-aligned box resting on the table.

    Attributes:
        name: The object's name.
        id: Its segmentation id (>= 1).
        centre: ``(3,)`` [m].
        half: ``(3,)`` half extents [m].
        color: ``(r, g, b)`` in ``[0, 1]``.
    """

    name: str
    id: int
    centre: np.ndarray = field(repr=False)
    half: np.ndarray = field(repr=False)
    color: tuple[float, float, float]


BOXES = (
    Box("red", 1, np.array([0.06, -0.09, 0.025]), np.full(3, 0.025), (0.85, 0.12, 0.12)),
    Box("green", 2, np.array([0.08, 0.1, 0.02]), np.array([0.02, 0.03, 0.02]), (0.15, 0.7, 0.2)),
    Box("blue", 3, np.array([-0.1, 0.0, 0.03]), np.full(3, 0.03), (0.15, 0.25, 0.85)),
)
GOAL = np.array([0.0, 0.0, 0.02])
"""The scene's fixed keypoint ``goal`` [m]."""


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """World -> camera ``[R | t]`` ``(3, 4)`` of a camera at ``eye`` facing ``target``."""
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rot = np.stack([right, down, forward])
    return np.hstack([rot, (-rot @ eye)[:, None]])


def intrinsic() -> np.ndarray:
    """``K`` of both cameras."""
    w, h = SIZE
    return np.array([[FOCAL, 0.0, w / 2], [0.0, FOCAL, h / 2], [0.0, 0.0, 1.0]])


CAMERAS = {
    "front": look_at(np.array([0.55, -0.1, 0.45]), np.array([0.0, 0.0, 0.02])),
    "back": look_at(np.array([-0.45, 0.25, 0.5]), np.array([0.0, 0.0, 0.02])),
}


def _rays(extrinsic: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The camera centre ``(3,)`` and each pixel's ray ``(H, W, 3)`` (camera ``z`` = 1)."""
    w, h = SIZE
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    k_inv = np.linalg.inv(intrinsic())
    pix = np.stack([u, v, np.ones_like(u)], axis=-1) @ k_inv.T
    rot, t = extrinsic[:, :3], extrinsic[:, 3]
    return -rot.T @ t, pix @ rot


def _box_hit(box: Box, eye: np.ndarray, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ray parameter of the entry into ``box`` (inf: missed) and the entry face's normal."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (box.centre - box.half - eye) / rays
        t2 = (box.centre + box.half - eye) / rays
    near, far = np.minimum(t1, t2), np.maximum(t1, t2)
    t_near, t_far = np.max(near, axis=-1), np.min(far, axis=-1)
    hit = (t_near <= t_far) & (t_near > 0)
    axis = np.argmax(near, axis=-1)
    normal = np.zeros_like(rays)
    sign = -np.sign(np.take_along_axis(rays, axis[..., None], axis=-1))[..., 0]
    np.put_along_axis(normal, axis[..., None], sign[..., None], axis=-1)
    return np.where(hit, t_near, np.inf), normal


def render(extrinsic: np.ndarray, boxes: tuple[Box, ...] = BOXES) -> dict[str, np.ndarray]:
    """One camera's ``rgb`` (uint8), ``depth`` [m], ``segmentation`` and its ``K``, ``[R | t]``."""
    eye, rays = _rays(extrinsic)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_table = np.where(rays[..., 2] < 0, -eye[2] / rays[..., 2], np.inf)
    depth = t_table.copy()
    seg = np.zeros(depth.shape, np.int32)
    normal = np.broadcast_to(np.array([0.0, 0.0, 1.0]), rays.shape).copy()
    albedo = np.broadcast_to(np.array(TABLE_RGB), rays.shape).copy()
    for box in boxes:
        t, n = _box_hit(box, eye, rays)
        closer = t < depth
        depth[closer], seg[closer] = t[closer], box.id
        normal[closer], albedo[closer] = n[closer], box.color
    shade = 0.55 + 0.45 * np.clip(normal @ LIGHT, 0.0, 1.0)
    rgb = np.clip(albedo * shade[..., None] * 255.0, 0, 255).astype(np.uint8)
    empty = ~np.isfinite(depth)
    rgb[empty], depth[empty] = 0, 0.0
    return {
        "rgb": rgb,
        "depth": depth,
        "segmentation": seg,
        "intrinsic": intrinsic(),
        "extrinsic": extrinsic.copy(),
    }


def frames(with_segmentation: bool = True) -> dict[str, Any]:
    """Both cameras' frames and the objects (``{"cameras": ..., "objects": ...}``)."""
    cams = {name: render(e) for name, e in CAMERAS.items()}
    if not with_segmentation:
        for cam in cams.values():
            del cam["segmentation"]
    objects = {b.name: {"id": b.id, "half": b.half.tolist(), "color": list(b.color)} for b in BOXES}
    return {"cameras": cams, "objects": objects}


def truth_masks() -> dict[str, dict[str, np.ndarray]]:
    """Camera -> object -> its true pixels (from the renderer's segmentation)."""
    return {
        name: {b.name: render(e)["segmentation"] == b.id for b in BOXES}
        for name, e in CAMERAS.items()
    }


def object_infos(with_ids: bool = True) -> dict[str, ObjectInfo]:
    """What a segmenter may know of each box (ids only ``with_ids``: a real camera has none)."""
    return {
        b.name: ObjectInfo(b.name, b.id if with_ids else None, b.half.copy(), b.color)
        for b in BOXES
    }


def task() -> TaskGraph:
    """The scene as a one-agent task: a keypoint on each box and the fixed ``goal``."""
    objects = {
        b.name: {
            "kind": "box",
            "size": (2 * b.half).tolist(),
            "position": b.centre.tolist(),
            "color": list(b.color),
        }
        for b in BOXES
    }
    keypoints: dict[str, Any] = {b.name: {"object": b.name} for b in BOXES}
    keypoints["goal"] = {"position": GOAL.tolist()}
    grasp = [{"type": "grasp", "keypoint": "red"}]
    place = [
        {"type": "at", "keypoint": "red", "target": "goal", "tol": 0.01},
        {"type": "release", "keypoint": "red"},
    ]
    return load_task(
        {
            "name": "conformance_scene",
            "agents": [{"name": "a", "base": [0.0, -0.6, 0.0], "reach": 0.9}],
            "scene": {"objects": objects},
            "keypoints": keypoints,
            "nodes": [
                {"id": "grasp", "agent": "a", "constraints": grasp},
                {"id": "place", "agent": "a", "constraints": place},
            ],
            "edges": [
                {
                    "from": "grasp",
                    "to": "place",
                    "constraints": [{"type": "hold", "keypoint": "red"}],
                }
            ],
        }
    )


def truth() -> dict[str, np.ndarray]:
    """Keypoint -> its true position [m]."""
    out = {b.name: b.centre.copy() for b in BOXES}
    out["goal"] = GOAL.copy()
    return out


def observation(t: float = 0.0, with_frames: bool = True) -> Observation:
    """The world's observation at ``t``: the agent at rest above the table, true keypoints."""
    return Observation(
        t=t,
        q=np.array([[0.0, -0.35, 0.25, 0.0]]),
        qd=np.zeros((1, 4)),
        gripper_closed=np.zeros(1, dtype=bool),
        keypoints=truth(),
        keypoint_age=dict.fromkeys(truth(), 0.0),
        frames=frames() if with_frames else {},
    )

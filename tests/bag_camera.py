"""A test camera for the kinematic world: exact ray casting of its boxes (for bag tests).

The kinematic world has no renderer of its own here; this one casts one ray per pixel
centre ``K^-1 (u + 0.5, v + 0.5, 1)`` against every axis-aligned box (slab method) and the
table plane ``z = 0``, giving depth (the hit's camera ``z`` [m], quantised to ``mm`` when
asked, as a RealSense does), segmentation (object ids from 1, table 0) and a flat colour
per id.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from goc_framework.world import Command, Evaluation, Observation, World


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """World -> camera extrinsic ``[R | t]`` (OpenCV axes) of a camera at ``eye``."""
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z])
    return np.hstack([r, (-r @ eye)[:, None]])


def render(
    boxes: list[tuple[int, np.ndarray, np.ndarray]],
    intrinsic: np.ndarray,
    extrinsic: np.ndarray,
    size: tuple[int, int],
) -> tuple[np.ndarray, np.ndarray]:
    """Depth [m] and segmentation of ``(id, centre, half)`` boxes above the table ``z = 0``."""
    h, w = size
    v, u = np.mgrid[0:h, 0:w]
    pix = np.stack([u + 0.5, v + 0.5, np.ones_like(u, float)], axis=-1).reshape(-1, 3)
    d_cam = pix @ np.linalg.inv(intrinsic).T  # camera z = 1: ray length t is the depth
    r, t = extrinsic[:, :3], extrinsic[:, 3]
    origin, d = -r.T @ t, d_cam @ r
    with np.errstate(divide="ignore", invalid="ignore"):
        best = np.where(d[:, 2] < 0, -origin[2] / d[:, 2], np.inf)
    seg = np.zeros(len(d), int)
    for oid, centre, half in boxes:
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (centre - half - origin) / d
            t2 = (centre + half - origin) / d
        near = np.nanmax(np.minimum(t1, t2), axis=1)
        far = np.nanmin(np.maximum(t1, t2), axis=1)
        hit = (near <= far) & (near > 0) & (near < best)
        best[hit], seg[hit] = near[hit], oid
    depth = np.where(np.isfinite(best), best, 0.0)
    return depth.reshape(h, w), seg.reshape(h, w)


class CameraWorld(World):
    """The kinematic world seen by one overhead RGB-D camera (frames as ManiSkill's).

    Args:
        world: The kinematic world.
        size: Image ``(height, width)`` [px].
        quantise_mm: Round depths to whole millimetres.
    """

    name = "kinematic_camera"

    def __init__(self, world: Any, size: tuple[int, int] = (96, 96), quantise_mm: bool = True):
        self.world, self.size, self.quantise_mm = world, size, quantise_mm
        self.control_dt = world.control_dt
        f = 1.6 * size[1]
        self.intrinsic = np.array([[f, 0, size[1] / 2], [0, f, size[0] / 2], [0, 0, 1.0]])
        self.extrinsic = look_at(np.array([0.05, -0.45, 0.75]), np.array([0.0, 0.0, 0.0]))

    def reset(self, task: Any, seed: int) -> Observation:
        objects = task.scene["objects"]
        self.halves = {
            n: np.broadcast_to(np.asarray(o["size"], float), (3,)) / 2 for n, o in objects.items()
        }
        self.ids = {n: i + 1 for i, n in enumerate(sorted(objects))}
        return self._frames(self.world.reset(task, seed))

    def step(self, command: Command) -> Observation:
        return self._frames(self.world.step(command))

    def _frames(self, obs: Observation) -> Observation:
        boxes = [(self.ids[n], c, self.halves[n]) for n, c in self.world.objects.items()]
        depth, seg = render(boxes, self.intrinsic, self.extrinsic, self.size)
        if self.quantise_mm:
            depth = np.round(depth * 1e3) * 1e-3
        rgb = np.stack([(seg * 70) % 256, (seg * 130) % 256, np.full_like(seg, 90)], -1).astype(
            np.uint8
        )
        cam = {"rgb": rgb, "depth": depth, "segmentation": seg}
        cam |= {"intrinsic": self.intrinsic.copy(), "extrinsic": self.extrinsic.copy()}
        objects = {n: {"id": i, "half": self.halves[n].copy()} for n, i in self.ids.items()}
        obs.frames = {"cameras": {"top": cam}, "objects": objects}
        return obs

    def evaluate(self) -> Evaluation:
        return self.world.evaluate()

    def disturb(self, kind: str, **params: Any) -> dict[str, Any]:
        return self.world.disturb(kind, **params)

    @property
    def margins(self) -> dict[str, float]:
        return self.world.margins

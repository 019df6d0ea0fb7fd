"""Keypoints from RGB-D camera frames: object centroids from segmentation and depth.

A pixel ``(u, v)`` with depth ``d`` [m] back-projects (OpenCV pinhole, pixel centres at
``+0.5``) to ``p_c = d K^-1 (u + 0.5, v + 0.5, 1)`` in the camera and to
``p_w = R^T (p_c - t)`` in the world, with ``[R | t]`` the world-to-camera extrinsic.

The plain mean of an object's visible points lies on its near faces, about 15 mm from the
centre of a 4 cm cube seen from above at an angle. For a box of known half extents ``h``
this source uses its top face instead: the points within ``top_band`` of the highest one
give ``x, y`` (their mean) and ``z = z_top - h_z``. Without a known size it falls back to
the mean.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from goc_framework.errors import GocError
from goc_framework.graph import TaskGraph
from goc_framework.perception import Perception
from goc_framework.world import Observation


def backproject(
    depth: np.ndarray, intrinsic: np.ndarray, extrinsic: np.ndarray, mask: np.ndarray
) -> np.ndarray:
    """World points ``(N, 3)`` [m] of the masked pixels with a depth return."""
    v, u = np.nonzero(mask & (depth > 0))
    d = depth[v, u]
    fx, fy, cx, cy = intrinsic[0, 0], intrinsic[1, 1], intrinsic[0, 2], intrinsic[1, 2]
    cam = np.stack([(u + 0.5 - cx) * d / fx, (v + 0.5 - cy) * d / fy, d], axis=1)
    rot, trans = extrinsic[:, :3], extrinsic[:, 3]
    return (cam - trans) @ rot


def box_centre(points: np.ndarray, half: np.ndarray | None, top_band: float) -> np.ndarray:
    """The centre [m] of a box from its visible points (see the module docstring)."""
    if half is None:
        return points.mean(axis=0)
    top = float(points[:, 2].max())
    face = points[points[:, 2] >= top - top_band]
    return np.array([*face[:, :2].mean(axis=0), top - float(half[2])])


class RgbdPerception(Perception):
    """Object keypoints from segmentation + depth of every camera in ``obs.frames``.

    Needs ``frames = {"cameras": {NAME: {"depth", "segmentation", "intrinsic",
    "extrinsic"}}, "objects": {OBJECT: {"id", "half"}}}`` (``env=maniskill
    env.cameras=true``). Points of all cameras are fused. An object with fewer than
    ``min_pixels`` visible pixels is not observed this frame (the planner holds its last
    estimate, and its age grows), and so is one whose visible pixels fall below
    ``min_visible`` of the most seen so far (partly hidden, by a gripper say, its top face
    gives a biased centre). Confidence: the visible pixels over the most seen so far.
    When the world also reports true keypoints, the error is recorded per call and
    summarised (:meth:`summary`).

    Args:
        min_pixels: Fewest pixels that make an observation.
        min_visible: Smallest fraction of the most pixels seen that makes an observation.
        top_band: Thickness of the top-face band [m].
    """

    name = "rgbd"

    def __init__(
        self, min_pixels: int = 6, min_visible: float = 0.6, top_band: float = 0.004
    ) -> None:
        self.min_pixels = int(min_pixels)
        self.min_visible = float(min_visible)
        self.top_band = float(top_band)
        self.task: TaskGraph | None = None
        self.errors: list[dict[str, float]] = []
        self.best: dict[str, int] = {}

    def reset(self, task: TaskGraph) -> None:
        """Start an episode of ``task``."""
        self.task, self.errors, self.best = task, [], {}

    def _points(self, frames: Mapping[str, Any], object_id: int) -> np.ndarray:
        parts = [
            backproject(c["depth"], c["intrinsic"], c["extrinsic"], c["segmentation"] == object_id)
            for c in frames["cameras"].values()
        ]
        return np.concatenate(parts) if parts else np.zeros((0, 3))

    def observe(self, obs: Observation) -> Observation:
        """Estimate every object keypoint from the frames (fixed keypoints pass through).

        Raises:
            GocError: The observation has no camera frames, or an object has no id.
        """
        if self.task is None:
            raise GocError("perception=rgbd: reset(task) first")
        frames = obs.frames
        if not frames or "cameras" not in frames or not frames["cameras"]:
            raise GocError(
                "perception=rgbd needs camera frames and the world gives none; "
                "use a world with cameras (env=maniskill env.cameras=true)"
            )
        objects = frames.get("objects", {})
        out, conf, err = {}, {}, {}
        for k, spec in self.task.keypoints.items():
            if spec.object is None:
                if k in obs.keypoints:
                    out[k], conf[k] = np.asarray(obs.keypoints[k], float), 1.0
                continue
            if spec.object not in objects:
                raise GocError(
                    f"perception=rgbd: no segmentation id for object {spec.object!r} "
                    f"(keypoint {k!r}); objects in the frames: {sorted(objects)}"
                )
            info = objects[spec.object]
            pts = self._points(frames, int(info["id"]))
            if len(pts) < self.min_pixels:
                continue
            self.best[k] = max(self.best.get(k, 0), len(pts))
            if len(pts) < self.min_visible * self.best[k]:
                continue
            half = None if info.get("half") is None else np.asarray(info["half"], float)
            out[k] = box_centre(pts, half, self.top_band)
            conf[k] = len(pts) / self.best[k]
            if k in obs.keypoints:
                err[k] = float(np.linalg.norm(out[k] - np.asarray(obs.keypoints[k], float)))
        self.errors.append(err)
        return dataclasses.replace(
            obs, keypoints=out, keypoint_age=dict.fromkeys(out, 0.0), keypoint_confidence=conf
        )

    def summary(self) -> dict[str, Any]:
        """Keypoint error against the world's truth [m]: per cycle (mean) and overall."""
        per_cycle = [float(np.mean(list(e.values()))) if e else None for e in self.errors]
        values = [v for e in self.errors for v in e.values()]
        keys = sorted({k for e in self.errors for k in e})
        seen = {k: sum(k in e for e in self.errors) / max(len(self.errors), 1) for k in keys}
        return {
            "keypoint_error_mean_m": float(np.mean(values)) if values else None,
            "keypoint_error_max_m": float(np.max(values)) if values else None,
            "keypoint_error_per_cycle_m": per_cycle,
            "observed_fraction": seen,
        }

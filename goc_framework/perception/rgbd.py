"""Keypoints from RGB-D camera frames: object centroids from segmentation and depth.

A pixel ``(u, v)`` with depth ``d`` [m] back-projects (OpenCV pinhole, pixel centres at
``+0.5``) to ``p_c = d K^-1 (u + 0.5, v + 0.5, 1)`` in the camera and to
``p_w = R^T (p_c - t)`` in the world, with ``[R | t]`` the world-to-camera extrinsic.

The plain mean of an object's visible points lies on its near faces, about 15 mm from the
centre of a 4 cm cube seen from above at an angle. For a box of known half extents ``h``
this source uses its top face instead: the points within ``top_band`` of the highest one,
``z = z_top - h_z``, and ``x, y`` from the face's edges. In the box frame (yaw ``psi`` of
the smallest rectangle around the face's points) every visible face point ``u`` satisfies
``|u - c| <= h``, so the centre lies in ``[max u - h, min u + h]`` per axis: a point when the
whole face is seen, an interval when a gripper hides part of it. The estimate is the point
of that set nearest the previous one (its midpoint at first), so a partly hidden box keeps
its estimate while it stays consistent with what is seen, and a moved one follows its
visible edges. (The mean of a partly hidden face is biased towards the visible part, by
6-7 mm under an approaching gripper.) Without a known size it falls back to the mean.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from goc_framework.errors import ConfigError, GocError
from goc_framework.interfaces.perception import Perception
from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import TaskGraph

FULL_VIEW = 0.9
"""Visible fraction (of the most pixels seen) from which a face's yaw is re-estimated."""
SLACK = 1e-3
"""How far [m] an estimate may lie outside the consistent set of centres (pixel size)."""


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


def rot2(psi: float) -> np.ndarray:
    """The 2-D rotation by ``psi`` [rad]."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s], [s, c]])


def face_yaw(xy: np.ndarray, half: np.ndarray, steps: int = 45) -> float:
    """Yaw ``psi`` [rad] of the smallest-area rectangle around the points ``xy`` ``(N, 2)``.

    Searched on a grid of ``steps`` angles in ``[0, pi/2)``; of the two equivalent answers
    ``psi`` and ``psi + pi/2`` the one whose long side matches the box's long side
    (``half`` ``(>=2,)`` [m]) is returned.
    """
    psi = np.arange(steps) * (np.pi / 2 / steps)
    c, s = np.cos(psi), np.sin(psi)
    u = xy[:, :1] * c + xy[:, 1:2] * s
    v = -xy[:, :1] * s + xy[:, 1:2] * c
    extent_u, extent_v = np.ptp(u, axis=0), np.ptp(v, axis=0)
    k = int(np.argmin(extent_u * extent_v))
    best = float(psi[k])
    if (extent_u[k] >= extent_v[k]) != (half[0] >= half[1]):
        best += np.pi / 2
    return best


def top_face(points: np.ndarray, top_band: float) -> tuple[np.ndarray, float]:
    """``(xy, z_top)``: the ``(N, 2)`` points within ``top_band`` [m] of the highest one."""
    top = float(points[:, 2].max())
    return points[points[:, 2] >= top - top_band, :2], top


@dataclasses.dataclass(frozen=True)
class TopFace:
    """A box's visible top face in the box frame (see the module docstring).

    Attributes:
        top: ``z_top`` [m].
        rot: ``R(psi)``, box frame -> world (``x, y``).
        lo: ``max u - h`` per box axis [m].
        hi: ``min u + h`` per box axis [m]: ``[lo, hi]`` holds every consistent centre.
    """

    top: float
    rot: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def of(cls, xy: np.ndarray, top: float, half: np.ndarray, yaw: float | None) -> TopFace:
        """The face of the top-face points ``xy`` [m] (its yaw estimated when ``None``)."""
        rot = rot2(face_yaw(xy, half) if yaw is None else float(yaw))
        uv = xy @ rot  # box-frame coordinates
        return cls(top, rot, uv.max(axis=0) - half[:2], uv.min(axis=0) + half[:2])

    def contains(self, centre: np.ndarray, slack: float) -> bool:
        """Whether the centre [m] agrees with every visible face point (within ``slack``)."""
        uv = np.asarray(centre, float)[:2] @ self.rot
        low, high = np.minimum(self.lo, self.hi) - slack, np.maximum(self.lo, self.hi) + slack
        return bool(np.all((uv >= low) & (uv <= high)))

    def centre(self, half: np.ndarray, prior: np.ndarray | None, slack: float) -> np.ndarray:
        """The consistent centre nearest ``prior`` (the set's middle without one) [m]."""
        lo, hi = self.lo, self.hi
        if prior is None or np.any(lo > hi + 2 * slack):
            uv = (lo + hi) / 2  # first sight, or a face larger than the box: its middle
        else:
            low, high = np.minimum(lo, hi), np.maximum(lo, hi)
            uv = np.clip(np.asarray(prior, float)[:2] @ self.rot, low - slack, high + slack)
        return np.array([*(self.rot @ uv), self.top - float(half[2])])


def box_centre(
    points: np.ndarray,
    half: np.ndarray | None,
    top_band: float,
    prior: np.ndarray | None = None,
    yaw: float | None = None,
    slack: float = SLACK,
) -> np.ndarray:
    """The centre [m] of a box from its visible points (see the module docstring).

    Args:
        points: ``(N, 3)`` visible points [m].
        half: Half extents ``h`` [m], or ``None`` (then: the points' mean).
        top_band: Thickness of the top-face band [m].
        prior: The previous estimate [m]; the consistent centre nearest it is returned.
        yaw: The box's yaw ``psi`` [rad]; estimated from the face when ``None``.
        slack: How far [m] the estimate may lie outside the consistent set (pixel size).
    """
    if half is None:
        return points.mean(axis=0)
    return TopFace.of(*top_face(points, top_band), half, yaw).centre(half, prior, slack)


def consistent(
    points: np.ndarray,
    half: np.ndarray,
    top_band: float,
    prior: np.ndarray,
    yaw: float | None = None,
    slack: float = SLACK,
) -> bool:
    """Whether the centre ``prior`` [m] agrees with the visible face (within ``slack`` [m])."""
    return TopFace.of(*top_face(points, top_band), half, yaw).contains(prior, slack)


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
    needs_frames = True

    def __init__(
        self, min_pixels: int = 6, min_visible: float = 0.6, top_band: float = 0.004
    ) -> None:
        self.min_pixels = int(min_pixels)
        self.min_visible = float(min_visible)
        self.top_band = float(top_band)
        self.task: TaskGraph | None = None
        self.errors: list[dict[str, float]] = []
        self.best: dict[str, int] = {}
        self.last: dict[str, np.ndarray] = {}
        self.yaw: dict[str, float] = {}

    def reset(self, task: TaskGraph) -> None:
        """Start an episode of ``task``.

        Raises:
            ConfigError: A keypoint has an ``offset`` (this source estimates body centres).
        """
        offset = sorted(k for k, s in task.keypoints.items() if s.offset is not None)
        if offset:
            raise ConfigError(
                f"perception=rgbd estimates body centres only; keypoint(s) {offset} of task "
                f"{task.name!r} are offsets in a body's frame; valid for them: ground_truth, "
                "degraded (with source=ground_truth), replay"
            )
        self.task, self.errors, self.best = task, [], {}
        self.last, self.yaw = {}, {}

    def _points(self, frames: Mapping[str, Any], object_id: int) -> np.ndarray:
        parts = [
            backproject(c["depth"], c["intrinsic"], c["extrinsic"], c["segmentation"] == object_id)
            for c in frames["cameras"].values()
        ]
        return np.concatenate(parts) if parts else np.zeros((0, 3))

    def _centre(
        self, k: str, pts: np.ndarray, half: np.ndarray | None, conf: float
    ) -> np.ndarray | None:
        """Keypoint ``k``'s box centre, or ``None`` when it cannot be trusted this frame.

        The yaw of a face seen whole is kept for partial views. A box whose visible face no
        longer agrees with the previous estimate has moved; partly hidden (``conf`` below
        :data:`FULL_VIEW`) its face would give a biased centre, so it is not observed until
        it is seen whole (the planner holds its own estimate meanwhile).
        """
        prior = self.last.get(k)
        if half is None:
            self.last[k] = box_centre(pts, None, self.top_band)
            return self.last[k]
        xy, top = top_face(pts, self.top_band)
        if conf >= FULL_VIEW or k not in self.yaw:
            self.yaw[k] = face_yaw(xy, half)
        face = TopFace.of(xy, top, half, self.yaw[k])
        if prior is not None and conf < FULL_VIEW and not face.contains(prior, SLACK):
            return None  # moved and partly hidden: wait for a whole view
        self.last[k] = face.centre(half, prior, SLACK)
        return self.last[k]

    def observe(self, obs: Observation) -> Observation:
        """Estimate every object keypoint from the frames (fixed keypoints pass through).

        Raises:
            GocError: The observation has no camera frames, a camera has no segmentation
                image, or an object has no id.
        """
        if self.task is None:
            raise GocError("perception=rgbd: reset(task) first")
        frames = obs.frames
        if not frames or "cameras" not in frames or not frames["cameras"]:
            raise GocError(
                "perception=rgbd needs camera frames and the world gives none; "
                "use a world with cameras (env=maniskill env.cameras=true)"
            )
        for name, cam in frames["cameras"].items():
            if "segmentation" not in cam:
                raise GocError(
                    f"perception=rgbd needs segmentation images; camera {name!r} has none "
                    "(perception=klt does without)"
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
            seen = len(pts) / self.best[k]
            centre = self._centre(k, pts, half, seen)
            if centre is None:
                continue
            out[k], conf[k] = centre, seen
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

"""Keypoints from RGB-D video: cloth corners tracked by pyramidal Lucas-Kanade (KLT).

Every cloth-corner keypoint (``{object: CLOTH, corner: [sx, sy]}``) is an image point
tracked from frame to frame in each camera's grey image with OpenCV's pyramidal
Lucas-Kanade (``cv2.calcOpticalFlowPyrLK``), checked forward-backward: the point tracked
back to the previous frame must land within ``max_fb_error`` [px] of where it started.
A tracked point ``(x, y)`` (OpenCV pixel coordinates, pixel centres at integers) is lifted
to 3-D with the median depth ``d`` of the cloth's pixels around it, by the back-projection
of :mod:`goc_framework.perception.rgbd`: ``p_c = d K^-1 (x + 0.5, y + 0.5, 1)``,
``p_w = R^T (p_c - t)``.

Names come from pixels, never from simulator state: in the first frame the cloth's pixels
(segmentation) are back-projected, and corner ``(sx, sy)`` is the pixel whose world point
lies furthest along ``(sx, sy)`` from their mean. A track is lost when LK fails, the
forward-backward error is too large, too few cloth pixels surround the point (occluded, by a
gripper say: something stands over it, or one of the robot's grippers is over it within
``shadow_radius``) or its 3-D estimate jumps more than ``max_jump``; a lost keypoint is not
delivered (the planner holds its last estimate and ages it). It is re-detected among the
corners of the cloth's silhouette (``cv2.goodFeaturesToTrack`` on the cloth mask): the
candidate nearest to its predicted position within ``redetect_radius``. The prediction is
the last estimate, carried along with a closed gripper that was within ``carry_radius`` of
it when it was lost (the robot knows where its grippers are).

Confidence: ``(1 - e_fb / max_fb_error)`` times the share of cloth pixels around the point
over that of a corner (a quarter), clipped to ``[0, 1]``; estimates below
``min_confidence`` are not delivered. Several cameras are fused by the confidence-weighted
mean. Object keypoints that are not cloth corners come from
:class:`~goc_framework.perception.rgbd.RgbdPerception` (its ``segmenter``'s masks + depth);
fixed keypoints pass through. When the world also reports true keypoints, the error is
recorded per call and summarised.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from goc_framework.errors import GocError
from goc_framework.interfaces.perception import Perception
from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import TaskGraph
from goc_framework.perception.keypoint_errors import keypoint_error_stats
from goc_framework.perception.opencv import opencv
from goc_framework.perception.rgbd import RgbdPerception, backproject

log = logging.getLogger(__name__)

CAMERA_KEYS = ("rgb", "depth", "segmentation", "intrinsic", "extrinsic")
"""What every camera of ``obs.frames`` must hold for ``perception=klt``."""
OCCLUDER_GAP = 0.01
"""A non-cloth pixel this much nearer than the cloth around a point occludes it [m]."""
CORNER_SHARE = 0.25
"""Share of cloth pixels in the window around a cloth's (right-angled) corner."""


def check_frames(frames: Mapping[str, Any]) -> None:
    """Ensure ``frames`` has cameras with every field KLT needs.

    Raises:
        GocError: No cameras, or a camera lacks a field (the message names both).
    """
    if not frames or not frames.get("cameras"):
        raise GocError(
            "perception=klt needs camera frames and the world gives none; use a world with "
            "cameras (env=kinematic env.cameras=true, env=maniskill env.cameras=true)"
        )
    for name, cam in frames["cameras"].items():
        missing = [k for k in CAMERA_KEYS if k not in cam or cam[k] is None]
        if missing:
            raise GocError(
                f"perception=klt: camera {name!r} has no {', '.join(missing)} "
                f"(each camera needs {', '.join(CAMERA_KEYS)})"
            )
        k = np.asarray(cam["intrinsic"], float)
        e = np.asarray(cam["extrinsic"], float)
        if k.shape != (3, 3) or e.shape != (3, 4) or not np.all(np.isfinite(k)) or k[0, 0] <= 0:
            raise GocError(
                f"perception=klt: camera {name!r} needs intrinsic K (3, 3) with fx > 0 and "
                f"extrinsic [R | t] (3, 4), got {k.shape} and {e.shape}"
            )


def lift(
    point: np.ndarray, cam: Mapping[str, Any], mask: np.ndarray, half: int
) -> tuple[np.ndarray | None, float]:
    """The world point [m] of image point ``(x, y)`` and the share of ``mask`` around it.

    The masked pixels (with a return) of the ``(2 half + 1)^2`` window are back-projected;
    the point is where the pixel ray ``C + s D``, ``D = R^T K^-1 (x + 0.5, y + 0.5, 1)``,
    meets the horizontal plane at their median height (a corner lies on the cloth's
    boundary, where the depth of its own pixel is the table's or mixed). ``None`` when the
    window holds no masked pixel.
    """
    h, w = mask.shape
    u, v = round(point[0]), round(point[1])
    u0, u1, v0, v1 = max(u - half, 0), min(u + half + 1, w), max(v - half, 0), min(v + half + 1, h)
    if u0 >= u1 or v0 >= v1:
        return None, 0.0
    window = np.zeros_like(mask)
    window[v0:v1, u0:u1] = True
    k = np.asarray(cam["intrinsic"], float)
    e = np.asarray(cam["extrinsic"], float)
    points = backproject(np.asarray(cam["depth"], float), k, e, window & mask)
    share = len(points) / float((2 * half + 1) ** 2)
    if not len(points):
        return None, 0.0
    rot, trans = e[:, :3], e[:, 3]
    ray = rot.T @ np.linalg.solve(k, np.array([point[0] + 0.5, point[1] + 0.5, 1.0]))
    centre = -rot.T @ trans
    z = float(np.median(points[:, 2]))
    if abs(ray[2]) < 1e-6:
        return np.median(points, axis=0), share
    return centre + (z - centre[2]) / ray[2] * ray, share


@dataclass
class Track:
    """One keypoint's track in one camera.

    Attributes:
        point: ``(2,)`` image point (OpenCV pixel coordinates), or ``None`` when lost.
        confidence: Confidence of the last estimate.
    """

    point: np.ndarray | None = None
    confidence: float = 0.0


@dataclass
class CameraState:
    """What KLT keeps of one camera between frames."""

    grey: np.ndarray | None = None
    tracks: dict[str, Track] = field(default_factory=dict)


class KltPerception(Perception):
    """Cloth corners by KLT tracking, other objects by segmentation (module docstring).

    Args:
        window: Side of the Lucas-Kanade window [px].
        levels: Pyramid levels above the image.
        max_fb_error: Largest forward-backward error of a good track [px].
        depth_window: Half side of the window that gives a point's depth [px].
        min_confidence: Smallest confidence that is delivered.
        max_jump: Largest change of a delivered estimate between two frames [m].
        redetect_radius: Largest distance of a re-detected corner from its prediction [m].
        carry_radius: A keypoint lost within this of a closed gripper moves with it [m].
        snap: A tracked point snaps to a silhouette corner at most this far [px].
        shadow_radius: A keypoint with a gripper over it within this (horizontally) is
            not observed [m].
        min_pixels: ``min_pixels`` of the segmentation source (other objects).
        min_visible: ``min_visible`` of the segmentation source.
        top_band: ``top_band`` of the segmentation source [m].
        segmenter: The segmenter of the other objects (``sim``, ``color``; see
            :class:`~goc_framework.perception.rgbd.RgbdPerception`). The cloth's own
            silhouette comes from the world's segmentation image.
        segmenter_params: Its parameters.
        colors: Object -> colour for it (``perception.colors``).
    """

    name = "klt"
    needs_frames = True

    def __init__(
        self,
        window: int = 9,
        levels: int = 2,
        max_fb_error: float = 1.0,
        depth_window: int = 2,
        min_confidence: float = 0.3,
        max_jump: float = 0.04,
        redetect_radius: float = 0.05,
        carry_radius: float = 0.05,
        snap: float = 3.0,
        shadow_radius: float = 0.05,
        min_pixels: int = 6,
        min_visible: float = 0.6,
        top_band: float = 0.004,
        segmenter: str = "sim",
        segmenter_params: dict[str, Any] | None = None,
        colors: dict[str, Any] | None = None,
    ) -> None:
        self.window = int(window)
        self.levels = int(levels)
        self.max_fb_error = float(max_fb_error)
        self.depth_window = int(depth_window)
        self.min_confidence = float(min_confidence)
        self.max_jump = float(max_jump)
        self.redetect_radius = float(redetect_radius)
        self.carry_radius = float(carry_radius)
        self.snap = float(snap)
        self.shadow_radius = float(shadow_radius)
        self.segmentation = RgbdPerception(
            min_pixels, min_visible, top_band, segmenter, segmenter_params, colors
        )
        self.task: TaskGraph | None = None
        self.corners: dict[str, tuple[str, tuple[int, int]]] = {}
        self.cameras: dict[str, CameraState] = {}
        self.estimate: dict[str, np.ndarray] = {}
        self.carried: dict[str, tuple[int, np.ndarray]] = {}
        self.errors: list[dict[str, float]] = []
        self.counts = {"tracked": 0, "lost": 0, "redetected": 0}

    def reset(self, task: TaskGraph) -> None:
        """Start an episode of ``task``."""
        self.task = task
        self.corners = {
            k: (s.object, s.corner)
            for k, s in task.keypoints.items()
            if s.corner is not None and s.object is not None
        }
        others = {k: s for k, s in task.keypoints.items() if k not in self.corners}
        self.segmentation.reset(dataclasses.replace(task, keypoints=others))
        self.cameras, self.estimate, self.carried = {}, {}, {}
        self.errors = []
        self.counts = {"tracked": 0, "lost": 0, "redetected": 0}

    def observe(self, obs: Observation) -> Observation:
        """Track the cloth corners, estimate the other keypoints (module docstring).

        Raises:
            GocError: No camera frames, a camera without a field KLT needs, or no
                segmentation id for a keypoint's object.
        """
        if self.task is None:
            raise GocError("perception=klt: reset(task) first")
        check_frames(obs.frames)
        seen = self.segmentation.observe(obs)
        out, conf = dict(seen.keypoints), dict(seen.keypoint_confidence)
        err = dict(self.segmentation.errors[-1]) if self.segmentation.errors else {}
        if self.corners:
            found = self._corners(obs)
            for k, (p, c) in found.items():
                out[k], conf[k] = p, c
                if k in obs.keypoints:
                    err[k] = float(np.linalg.norm(p - np.asarray(obs.keypoints[k], float)))
        self.errors.append(err)
        return dataclasses.replace(
            obs, keypoints=out, keypoint_age=dict.fromkeys(out, 0.0), keypoint_confidence=conf
        )

    def _corners(self, obs: Observation) -> dict[str, tuple[np.ndarray, float]]:
        """Every camera's corner estimates, fused; lost and carried bookkeeping."""
        objects = obs.frames.get("objects", {})
        per_key: dict[str, list[tuple[np.ndarray, float]]] = {k: [] for k in self.corners}
        for k in list(self.carried):
            self._predict(k, obs)
        shadowed = self._shadowed(obs)
        for name, cam in obs.frames["cameras"].items():
            state = self.cameras.setdefault(name, CameraState())
            for k, est in self._camera(state, cam, objects, obs, shadowed).items():
                per_key[k].append(est)
        out: dict[str, tuple[np.ndarray, float]] = {}
        for k, ests in per_key.items():
            if not ests:
                self._lose(k, obs)
                continue
            weights = np.array([c for _, c in ests])
            point = np.average(np.array([p for p, _ in ests]), axis=0, weights=weights)
            out[k] = (point, float(weights.max()))
            self.estimate[k] = point
            self.carried.pop(k, None)
        return out

    def _shadowed(self, obs: Observation) -> set[str]:
        """Keypoints with a gripper over them (not observed this frame).

        A gripper is over a keypoint within ``shadow_radius`` horizontally of its last
        estimate and not below it: it hides it, and its edges make false silhouette corners.
        """
        q = np.asarray(obs.q, float)[:, :3]
        out = set()
        for k, p in self.estimate.items():
            horizontal = np.linalg.norm(q[:, :2] - p[:2], axis=1)
            if np.any((horizontal <= self.shadow_radius) & (q[:, 2] >= p[2] - 0.01)):
                out.add(k)
        return out

    def _lose(self, k: str, obs: Observation) -> None:
        """Remember which closed gripper (if any) carries lost keypoint ``k``."""
        self.counts["lost"] += 1
        if k in self.carried or k not in self.estimate:
            return
        q = np.asarray(obs.q, float)[:, :3]
        closed = np.flatnonzero(np.asarray(obs.gripper_closed, bool))
        if len(closed):
            dist = np.linalg.norm(q[closed] - self.estimate[k], axis=1)
            j = int(closed[np.argmin(dist)])
            if float(dist.min()) <= self.carry_radius:
                self.carried[k] = (j, self.estimate[k] - q[j])

    def _predict(self, k: str, obs: Observation) -> np.ndarray | None:
        """Where lost keypoint ``k`` should be now (module docstring)."""
        if k in self.carried:
            j, offset = self.carried[k]
            if bool(np.asarray(obs.gripper_closed)[j]):
                self.estimate[k] = np.asarray(obs.q, float)[j, :3] + offset
            else:
                del self.carried[k]  # let go: it fell about where the gripper opened
        return self.estimate.get(k)

    def _camera(
        self,
        state: CameraState,
        cam: Mapping[str, Any],
        objects: Mapping[str, Any],
        obs: Observation,
        shadowed: set[str],
    ) -> dict[str, tuple[np.ndarray, float]]:
        """This camera's estimates: track, check, lift, re-detect the lost (not the shadowed)."""
        cv2 = opencv("perception=klt")
        grey = cv2.cvtColor(np.ascontiguousarray(cam["rgb"], dtype=np.uint8), cv2.COLOR_RGB2GRAY)
        masks = {c: self._mask(cam, objects, c) for c, _ in self.corners.values()}
        found = {c: _silhouette_corners(m) for c, m in masks.items()}
        out: dict[str, tuple[np.ndarray, float]] = {}
        if state.grey is None:
            for k, (cloth, corner) in self.corners.items():
                state.tracks[k] = Track(_extreme_pixel(cam, masks[cloth], corner), 1.0)
        else:
            self._track(state, grey)
        for k, (cloth, _) in self.corners.items():
            track = state.tracks.setdefault(k, Track())
            if k in shadowed:
                track.point = None
                continue
            est = self._check(k, track, cam, masks[cloth], found[cloth])
            if est is None:
                est = self._redetect(k, track, cam, masks[cloth], found[cloth], obs)
            if est is not None:
                out[k] = est
        state.grey = grey
        return out

    def _mask(self, cam: Mapping[str, Any], objects: Mapping[str, Any], cloth: str) -> np.ndarray:
        if cloth not in objects:
            raise GocError(
                f"perception=klt: no segmentation id for cloth {cloth!r}; objects in the "
                f"frames: {sorted(objects)}"
            )
        return np.asarray(cam["segmentation"]) == int(objects[cloth]["id"])

    def _track(self, state: CameraState, grey: np.ndarray) -> None:
        """Move every live track by LK from the previous frame, forward-backward checked."""
        cv2 = opencv("perception=klt")
        keys = [k for k, t in state.tracks.items() if t.point is not None]
        if not keys or state.grey is None:
            return
        prev = np.array([state.tracks[k].point for k in keys], np.float32).reshape(-1, 1, 2)
        params = {
            "winSize": (self.window, self.window),
            "maxLevel": self.levels,
            "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03),
        }
        nxt, ok, _ = cv2.calcOpticalFlowPyrLK(state.grey, grey, prev, None, **params)
        back, ok_back, _ = cv2.calcOpticalFlowPyrLK(grey, state.grey, nxt, None, **params)
        fb = np.linalg.norm((back - prev).reshape(-1, 2), axis=1)
        for i, k in enumerate(keys):
            good = bool(ok[i, 0]) and bool(ok_back[i, 0]) and fb[i] <= self.max_fb_error
            track = state.tracks[k]
            track.point = nxt[i, 0].astype(float) if good else None
            track.confidence = float(1.0 - fb[i] / self.max_fb_error) if good else 0.0

    def _check(
        self, k: str, track: Track, cam: Mapping[str, Any], mask: np.ndarray, found: np.ndarray
    ) -> tuple[np.ndarray, float] | None:
        """The 3-D estimate of a live track, or ``None`` (and the track lost).

        The tracked point snaps to the nearest silhouette corner within ``snap`` pixels
        (none: lost), and it is lost when something lies in front of it (occluded).
        """
        if track.point is None:
            return None
        if not len(found):
            track.point = None
            return None
        near = np.linalg.norm(found - track.point, axis=1)
        if float(near.min()) > self.snap:
            track.point = None
            return None
        track.point = found[int(np.argmin(near))].copy()
        if _occluded(track.point, cam, mask, self.depth_window + 1):
            track.point = None
            return None
        point, share = lift(track.point, cam, mask, self.depth_window)
        conf = min(1.0, share / CORNER_SHARE) * track.confidence
        last = self.estimate.get(k)
        jumped = point is not None and last is not None and k not in self.carried
        if (
            jumped
            and point is not None
            and last is not None
            and float(np.linalg.norm(point - last)) > self.max_jump
        ):
            point = None
        if point is None or conf < self.min_confidence:
            track.point = None
            return None
        self.counts["tracked"] += 1
        return point, float(conf)

    def _redetect(
        self,
        k: str,
        track: Track,
        cam: Mapping[str, Any],
        mask: np.ndarray,
        found: np.ndarray,
        obs: Observation,
    ) -> tuple[np.ndarray, float] | None:
        """Re-detect lost keypoint ``k`` among the silhouette corners near its prediction."""
        predicted = self._predict(k, obs)
        if predicted is None or not len(found):
            return None
        best: tuple[float, np.ndarray, np.ndarray, float] | None = None
        for pixel in found:
            if _occluded(pixel, cam, mask, self.depth_window + 1):
                continue
            point, share = lift(pixel, cam, mask, self.depth_window)
            if point is None:
                continue
            dist = float(np.linalg.norm(point - predicted))
            if dist <= self.redetect_radius and (best is None or dist < best[0]):
                best = (dist, pixel, point, share)
        if best is None:
            return None
        dist, pixel, point, share = best
        conf = min(1.0, share / CORNER_SHARE) * (1.0 - dist / self.redetect_radius)
        if conf < self.min_confidence:
            return None
        track.point, track.confidence = pixel, 1.0
        self.counts["redetected"] += 1
        return point, float(conf)

    def summary(self) -> dict[str, Any]:
        """Keypoint errors against the world's truth [m], the corners' and the tracking counts.

        The keypoint errors are
        :func:`~goc_framework.perception.keypoint_errors.keypoint_error_stats` (per cycle,
        overall, per keypoint).
        """
        corner = [v for e in self.errors for k, v in e.items() if k in self.corners]
        return {
            "segmenter": self.segmentation.segmenter.name,
            **keypoint_error_stats(self.errors),
            "corner_error_mean_m": float(np.mean(corner)) if corner else None,
            "corner_error_p95_m": float(np.percentile(corner, 95)) if corner else None,
            "tracking": dict(self.counts),
        }


def _extreme_pixel(
    cam: Mapping[str, Any], mask: np.ndarray, corner: tuple[int, int]
) -> np.ndarray | None:
    """The cloth pixel whose world point lies furthest along ``corner`` from the cloth's mean."""
    points = backproject(
        np.asarray(cam["depth"], float),
        np.asarray(cam["intrinsic"], float),
        np.asarray(cam["extrinsic"], float),
        mask,
    )
    if not len(points):
        return None
    v, u = np.nonzero(mask & (np.asarray(cam["depth"]) > 0))
    score = (points[:, :2] - points[:, :2].mean(axis=0)) @ np.asarray(corner, float)
    i = int(np.argmax(score))
    return np.array([u[i], v[i]], float)


def _silhouette_corners(mask: np.ndarray) -> np.ndarray:
    """Corners ``(N, 2)`` (OpenCV pixel coordinates) of the silhouette ``mask``."""
    if not mask.any():
        return np.zeros((0, 2))
    cv2 = opencv("perception=klt")
    found = cv2.goodFeaturesToTrack(
        mask.astype(np.uint8) * 255, maxCorners=24, qualityLevel=0.05, minDistance=3
    )
    if found is None:
        return np.zeros((0, 2))
    return np.array([_outward(p, mask) for p in found.reshape(-1, 2).astype(float)])


def _outward(pixel: np.ndarray, mask: np.ndarray, half: int = 2) -> np.ndarray:
    """A silhouette corner moved half a pixel out of the mask, per image axis.

    A corner detected on a pixel mask sits on its outermost pixels' centres, half a pixel
    inside the boundary; the mask's centroid in the window around it says which way is out.
    """
    h, w = mask.shape
    u, v = round(pixel[0]), round(pixel[1])
    u0, u1, v0, v1 = max(u - half, 0), min(u + half + 1, w), max(v - half, 0), min(v + half + 1, h)
    rows, cols = np.nonzero(mask[v0:v1, u0:u1])
    if not len(rows):
        return pixel
    inward = np.array([cols.mean() + u0 - u, rows.mean() + v0 - v])
    return pixel - 0.5 * np.sign(np.round(inward, 6))


def _occluded(point: np.ndarray, cam: Mapping[str, Any], mask: np.ndarray, half: int) -> bool:
    """Whether something stands over the cloth around ``point`` (a gripper, say).

    Occluded: a pixel of the ``(2 half + 1)^2`` window that is not the cloth's
    back-projects more than ``OCCLUDER_GAP`` above the highest of the cloth's points there.
    """
    h, w = mask.shape
    u, v = round(point[0]), round(point[1])
    u0, u1, v0, v1 = max(u - half, 0), min(u + half + 1, w), max(v - half, 0), min(v + half + 1, h)
    window = np.zeros_like(mask)
    window[v0:v1, u0:u1] = True
    depth = np.asarray(cam["depth"], float)
    k, e = np.asarray(cam["intrinsic"], float), np.asarray(cam["extrinsic"], float)
    cloth = backproject(depth, k, e, window & mask)
    if not len(cloth):
        return True
    other = backproject(depth, k, e, window & ~mask)
    return bool(len(other) and other[:, 2].max() > cloth[:, 2].max() + OCCLUDER_GAP)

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

Sizes (``sizes``): ``auto`` takes the task file's, else the world's
(``frames["objects"][NAME]["half"]``, e.g. from a ManiSkill actor's collision shapes), else
measures them from good views (:mod:`goc_framework.perception.sizes`: the top face's
extents and its height above what it stands on; the median of a few views, then kept);
``measure`` always measures. :meth:`RgbdPerception.summary` says which source each body's
size came from.

Stray points: a pixel that took a body's colour across an occluding edge (a JPEG's chroma
bleeds by a pixel or two) carries the depth of what lies in front of the body, and seen
down a camera's ray from above, that is above it: one such point would make the top face
alone. An upright body spans ``2 h_z`` in ``z``, so the fits take only the points in the
``z`` window of ``2 (h_z + OUTSIDE_TOL)`` that holds the most of them
(:func:`upright_points`); whether the body is upright, all of them say (``max_outside``).

Held boxes: a box in a closed gripper moves with it, and the consistent centre nearest its
last estimate trails it; it is observed only where its visible face pins its centre (the
set above at most ``HELD_SPREAD`` wide), else the planner carries it with its gripper.
Given objects: a keypoint on an object the world gives (``frames["given"][OBJECT]``, a
position [m]: a goal marker hidden from the cameras) passes through like a fixed one.

Which pixels are which object comes from a segmenter (``segmenter``: ``sim``, the world's
segmentation image, or ``color``; see :mod:`goc_framework.perception.segmenters`). A keypoint
with an object-frame ``offset`` ``o`` (a handle) is ``c + R_z(psi) o`` from the body's
centre ``c`` and yaw ``psi`` (:mod:`goc_framework.perception.pose`; a box with a handle
gets its yaw over the full turn from its silhouette, any other from its face, the
symmetric yaw nearest the last one).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from goc_framework.errors import ConfigError, GocError, choices
from goc_framework.interfaces.options import real_param
from goc_framework.interfaces.perception import Perception
from goc_framework.interfaces.world import Observation
from goc_framework.model.colors import parse_color
from goc_framework.model.graph import KeypointSpec, TaskGraph
from goc_framework.model.scene import ObjectSpec, parse_objects
from goc_framework.perception.keypoint_errors import keypoint_error_stats
from goc_framework.perception.pose import (
    body_point,
    handle_pose,
    off_handle,
    rot2,
    symmetric_yaw,
)
from goc_framework.perception.segmenters import Mask, ObjectInfo, create_segmenter
from goc_framework.perception.sizes import (
    BELOW_TOP,
    FaceMeasure,
    box_half,
    densest_window,
    face_yaw,
    fuse,
    measure_face,
    surface_height,
    view_points,
)

FULL_VIEW = 0.9
"""Visible fraction (of the most pixels seen) from which a face's yaw is re-estimated."""
SLACK = 1e-3
"""How far [m] an estimate may lie outside the consistent set of centres (pixel size)."""
OUTSIDE_TOL = 0.006
"""How far [m] a body's point may lie outside its estimated upright box and count inside."""
GRIP_REACH = 0.02
"""How far [m] outside the bounding box of a body's points a gripper may be and hold it."""
SIZES = ("auto", "measure")
"""The values of ``sizes``: where a body's half extents come from."""
MEASURE_REACH = 0.05
"""How far [m] outside the bounding box of a body's points every gripper is for a size view."""
REST = 2e-3
"""How little [m] a body's face moves between frames for it to count as at rest."""
MEASURE_SAMPLES = 5
"""How many size views are fused (median) into a body's measured size, then kept."""
MIN_FACE_POINTS = 15
"""Fewest top-face points that make a size view."""
HELD_SPREAD = 0.004
"""Widest [m] consistent set of centres (per box axis) from which a held box is observed."""
HELD_PIXELS = 2.0
"""... or that many pixel footprints at the body (a coarse camera's whole face is as wide)."""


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


def upright_points(points: np.ndarray, half: np.ndarray) -> np.ndarray:
    """The points ``(N, 3)`` [m] an upright body of half extents ``h`` can hold.

    Upright (a handle lies within its height), a body spans ``2 h_z`` in ``z``: of the
    points, those in the ``z`` window of ``2 (h_z + OUTSIDE_TOL)`` that holds the most of
    them (:func:`densest_window`; ``OUTSIDE_TOL`` as in :meth:`RgbdPerception._outside`).
    A point above it (what lies in front of the body, seen down a camera's ray) would
    otherwise make the top face alone.
    """
    return points[densest_window(points[:, 2], 2 * (float(half[2]) + OUTSIDE_TOL))]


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

    def spread(self) -> float:
        """Widest extent [m] of ``[lo, hi]`` over the box axes (about 0 for a whole face)."""
        return float(np.max(self.hi - self.lo))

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
    """Object keypoints from masks + depth of every camera in ``obs.frames``.

    Needs ``frames = {"cameras": {NAME: {"rgb", "depth", "intrinsic", "extrinsic",
    ["segmentation"]}}, "objects": {OBJECT: {"id", "half", "color"}}}`` (``env=maniskill``,
    ``env=kinematic``: cameras render for this source). The segmenter gives each object's
    pixels per camera; the points of all cameras are fused. An object with fewer than
    ``min_pixels`` visible pixels is not observed this frame (the planner holds its last
    estimate, and its age grows), and so is one whose visible pixels fall below
    ``min_visible`` of the most seen so far (partly hidden, by a gripper say, its top face
    gives a biased centre). Confidence: the visible pixels over the most seen so far, times
    the segmenter's confidence. When the world also reports true keypoints, the error is
    recorded per call and summarised (:meth:`summary`).

    Args:
        min_pixels: Fewest pixels that make an observation.
        min_visible: Smallest fraction of the most pixels seen that makes an observation.
        top_band: Thickness of the top-face band [m].
        segmenter: The registered segmenter (``goc_framework.segmenters``): ``sim`` (the
            world's segmentation image) or ``color``.
        segmenter_params: The segmenter's parameters.
        colors: Object -> colour (a palette name or ``[r, g, b]`` in 0-1), over what the
            world and the task file say (ManiSkill's own env ids say nothing).
        max_outside: A box with more than this share of its points outside its estimated
            upright box (tipped over, or tilted in a grip) is not observed that frame.
        max_grip_tilt: A body within reach of a closed gripper tilted by more than this
            [rad] (``|theta|``) is not observed: tilted, its silhouette no longer gives its
            centre (a cup on its side looks like an upright box 1-1.5 cm off), and the
            planner carries it with the gripper instead.
        sizes: Where a body's half extents come from: ``auto`` (the task file's, else the
            world's ``frames["objects"][NAME]["half"]``, else measured from the frames) or
            ``measure`` (always measured, :mod:`goc_framework.perception.sizes`: a check of
            the estimator on scenes of known size). Until measured, a body's centre is the
            mean of its points.

    Raises:
        ConfigError: ``sizes`` is not one of :data:`SIZES` (or another option is invalid).
    """

    name = "rgbd"
    needs_frames = True

    def __init__(
        self,
        min_pixels: int = 6,
        min_visible: float = 0.6,
        top_band: float = 0.004,
        segmenter: str = "sim",
        segmenter_params: dict[str, Any] | None = None,
        colors: dict[str, Any] | None = None,
        max_outside: float = 0.3,
        max_grip_tilt: float = 0.35,
        sizes: str = "auto",
    ) -> None:
        if sizes not in SIZES:
            raise ConfigError(f"perception.sizes: unknown value {sizes!r}; valid: {choices(SIZES)}")
        self.sizes = str(sizes)
        self.min_pixels = int(min_pixels)
        self.max_outside = real_param("max_outside", max_outside, low=0.0, high=1.0)
        self.max_grip_tilt = real_param("max_grip_tilt", max_grip_tilt, low=0.0, strict=True)
        self.min_visible = float(min_visible)
        self.top_band = float(top_band)
        self.segmenter = create_segmenter(segmenter, segmenter_params)
        self.colors = {str(k): parse_color(v, f"colors.{k}") for k, v in dict(colors or {}).items()}
        self.task: TaskGraph | None = None
        self.specs: dict[str, ObjectSpec] = {}
        self.errors: list[dict[str, float]] = []
        self.best: dict[str, int] = {}
        self.last: dict[str, np.ndarray] = {}
        self.yaw: dict[str, float] = {}
        self.given: dict[str, np.ndarray] = {}
        self._reset_sizes()

    def _reset_sizes(self) -> None:
        """Forget every body's measured size and its size views (a new episode)."""
        self.views: dict[str, list[np.ndarray]] = {}
        self.measured: dict[str, np.ndarray] = {}
        self.faces: dict[str, tuple[int, FaceMeasure]] = {}
        self.probe: dict[str, FaceMeasure] = {}
        self.used: dict[str, tuple[np.ndarray | None, str]] = {}
        self.frame = 0

    def reset(self, task: TaskGraph) -> None:
        """Start an episode of ``task``.

        Raises:
            ConfigError: ``colors`` names an object that no keypoint of the task is on.
        """
        bodies = sorted({s.object for s in task.keypoints.values() if s.object is not None})
        unknown = sorted(set(self.colors) - set(bodies))
        if unknown:
            raise ConfigError(
                f"perception.colors: no keypoint of task {task.name!r} is on object(s) "
                f"{unknown}; valid: {choices(bodies)}"
            )
        objects = (task.scene or {}).get("objects")
        shared = {}
        if isinstance(objects, dict):
            boxes = {n: o for n, o in objects.items() if o.get("kind", "cube") != "cloth"}
            shared = {s.name: s for s in parse_objects(boxes)} if boxes else {}
        self.task, self.specs, self.errors, self.best = task, shared, [], {}
        self.last, self.yaw, self.given = {}, {}, {}
        self._reset_sizes()
        self.segmenter.reset(self._infos({}, bodies))

    def _size(
        self, name: str, info: Mapping[str, Any], spec: ObjectSpec | None
    ) -> tuple[np.ndarray | None, str]:
        """Body ``name``'s half extents [m] (or ``None``) and their source.

        ``auto``: the task file's (``task``), else the frames' (their ``half_source``,
        ``world`` when unsaid), else the measured one (``measured``); ``measure``: only the
        measured one. ``none`` until it is measured.
        """
        if self.sizes == "auto":
            if spec is not None:
                return np.asarray(spec.half, float), "task"
            if info.get("half") is not None:
                return np.asarray(info["half"], float), str(info.get("half_source") or "world")
        if name in self.measured:
            return self.measured[name], "measured"
        return None, "none"

    def _infos(self, frames: Mapping[str, Any], names: list[str]) -> dict[str, ObjectInfo]:
        """What the segmenter may know of each object: its size (:meth:`_size`), its colour.

        The colour: ``colors``, else the frames', else the task file's.
        """
        given = frames.get("objects", {}) if frames else {}
        out = {}
        for name in names:
            info, spec = given.get(name) or {}, self.specs.get(name)
            half, source = self._size(name, info, spec)
            if frames:
                self.used[name] = (half, source)
            color = self.colors.get(name) or info.get("color")
            if color is None and spec is not None:
                color = spec.color
            rgb = None if color is None else (float(color[0]), float(color[1]), float(color[2]))
            out[name] = ObjectInfo(
                name,
                None if info.get("id") is None else int(info["id"]),
                None if half is None else np.asarray(half, float),
                rgb,
            )
        return out

    def _points(self, frames: Mapping[str, Any], masks: Mapping[str, Mask]) -> np.ndarray:
        parts = [
            backproject(c["depth"], c["intrinsic"], c["extrinsic"], masks[n].pixels)
            for n, c in frames["cameras"].items()
            if n in masks and masks[n].pixels.any()
        ]
        return np.concatenate(parts) if parts else np.zeros((0, 3))

    def _yaw(
        self, name: str, pts: np.ndarray, xy: np.ndarray, half: np.ndarray, whole: bool
    ) -> float:
        """Body ``name``'s yaw [rad]: kept from a whole view, with a handle over a full turn.

        A body with a handle is fitted on the top view of all its points ``pts`` [m] (the
        walls of an upright body project into its footprint; the top face of one lifted by
        its handle, and so slightly tipped, lies only on the handle's side); any other on
        its top-face points ``xy`` [m].
        """
        prior = self.yaw.get(name)
        if not whole and prior is not None:
            return prior
        spec = self.specs.get(name)
        if spec is not None and spec.handle is not None:
            return handle_pose(pts[:, :2], spec, prior, prior_centre=self.last.get(name))[0]
        yaw = face_yaw(xy, half)
        if prior is None and not self._has_offsets(name):
            return yaw  # centres only: the face's yaw as it comes (today's estimate)
        period = np.pi / 2 if abs(half[0] - half[1]) < 1e-6 else np.pi
        return symmetric_yaw(yaw, prior, period)

    def _has_offsets(self, name: str) -> bool:
        assert self.task is not None
        return any(s.object == name and s.offset is not None for s in self.task.keypoints.values())

    @staticmethod
    def _pin(frames: Mapping[str, Any], masks: Mapping[str, Mask]) -> float:
        """Widest set of centres [m] that pins a held body of ``masks``'s pixels.

        :data:`HELD_SPREAD`, or :data:`HELD_PIXELS` pixel footprints (``depth / f_x``, the
        median over the body's pixels: the camera that shows most of it) where wider.
        """
        sizes = [
            c["depth"][masks[n].pixels & (c["depth"] > 0)] / float(c["intrinsic"][0, 0])
            for n, c in frames["cameras"].items()
            if n in masks
        ]
        foot = np.concatenate(sizes) if sizes else np.zeros(0)
        return max(HELD_SPREAD, HELD_PIXELS * float(np.median(foot)) if len(foot) else 0.0)

    def _centre(
        self,
        name: str,
        pts: np.ndarray,
        half: np.ndarray | None,
        conf: float,
        pin: float | None = None,
    ) -> np.ndarray | None:
        """Body ``name``'s centre, or ``None`` when it cannot be trusted this frame.

        The yaw of a face seen whole is kept for partial views. A box whose visible face no
        longer agrees with the previous estimate has moved; partly hidden (``conf`` below
        :data:`FULL_VIEW`) its face would give a biased centre, so it is not observed until
        it is seen whole (the planner holds its own estimate meanwhile). A box held in a
        closed gripper (``pin`` given [m], :meth:`_pin`) moves with it, so the consistent
        centre nearest the previous estimate trails it: it is observed only where its
        visible face pins its centre (the set of consistent centres at most ``pin`` wide
        per axis); a hand camera that sees a held cube close up and cut by the fingers and
        the image border left a 14 mm wide set, and the estimate 16 mm off. Otherwise the
        planner carries it with its gripper (at first sight, with nothing to carry, the
        set's middle is taken). A body with a handle, once seen, is observed only from a
        view of at least :data:`FULL_VIEW` (a hand on its handle moves it, a cup above hides
        its far wall), and gets ``x, y`` from the top view of all its points
        (:func:`~goc_framework.perception.pose.handle_pose`: walls and handle bound the
        centre far tighter than its thin rim, which a grip by the handle tips) and ``z`` from
        its top. The fits take the points an upright body can hold
        (:func:`upright_points`); :meth:`_accept` judges the estimate on all of ``pts``.
        """
        prior = self.last.get(name)
        if half is None:
            self.last[name] = box_centre(pts, None, self.top_band)
            return self.last[name]
        fit = upright_points(pts, half)
        xy, top = top_face(fit, self.top_band)
        self.yaw[name] = self._yaw(name, fit, xy, half, conf >= FULL_VIEW)
        spec = self.specs.get(name)
        if spec is not None and spec.handle is not None:
            if prior is not None and conf < FULL_VIEW:
                return None  # partly hidden (a hand on the handle, a cup above): wait
            _, guess = handle_pose(fit[:, :2], spec, self.yaw[name])
            centre = np.array([guess[0], guess[1], top - float(half[2])])
            return self._accept(name, pts, centre, half)
        face = TopFace.of(xy, top, half, self.yaw[name])
        if pin is not None and prior is not None and face.spread() > pin:
            return None  # held, and too little of its face seen to pin it: the planner carries it
        if prior is not None and conf < FULL_VIEW and not face.contains(prior, SLACK):
            return None  # moved and partly hidden: wait for a whole view
        return self._accept(name, pts, face.centre(half, prior, SLACK), half)

    def _accept(
        self, name: str, pts: np.ndarray, centre: np.ndarray, half: np.ndarray
    ) -> np.ndarray | None:
        """``centre`` [m] as body ``name``'s estimate, unless its points do not fit there.

        A body not upright (a cup tipped to pour) has no top face to measure: more than
        ``max_outside`` of its points ``pts`` [m] lie outside its upright box at ``centre``.
        """
        if self._outside(name, pts, centre, half) > self.max_outside:
            return None
        self.last[name] = centre
        return centre

    def _outside(self, name: str, pts: np.ndarray, centre: np.ndarray, half: np.ndarray) -> float:
        """Share of body ``name``'s points ``(N, 3)`` [m] outside its upright box at ``centre``.

        In the body frame a point ``u = R_z(psi)^T (p - c)`` lies inside when
        ``|u| <= h + OUTSIDE_TOL`` per axis; a handle's points are left out first.
        """
        spec = self.specs.get(name)
        if spec is not None and spec.handle is not None:
            pts = pts[off_handle(pts[:, :2], centre, self.yaw[name], spec)]
        if not len(pts):
            return 0.0
        rot = rot2(self.yaw.get(name, 0.0))
        uv = (pts[:, :2] - centre[:2]) @ rot
        dz = np.abs(pts[:, 2] - centre[2])
        inside = np.all(np.abs(uv) <= half[:2] + OUTSIDE_TOL, axis=1) & (
            dz <= half[2] + OUTSIDE_TOL
        )
        return 1.0 - float(inside.mean())

    def _check_frames(self, frames: Mapping[str, Any], names: list[str]) -> None:
        """Cameras present; with a segmenter that reads ids, every object has one.

        Raises:
            GocError: No camera frames, or an object without a segmentation id.
        """
        if not frames or "cameras" not in frames or not frames["cameras"]:
            raise GocError(
                "perception=rgbd needs camera frames and the world gives none; "
                "use a world with cameras (env=maniskill env.cameras=true)"
            )
        if not self.segmenter.needs_ids:
            return
        objects = frames.get("objects", {})
        assert self.task is not None
        for name in names:
            if name not in objects:
                key = next(k for k, s in self.task.keypoints.items() if s.object == name)
                raise GocError(
                    f"perception=rgbd: no segmentation id for object {name!r} "
                    f"(keypoint {key!r}); objects in the frames: {sorted(objects)} "
                    "(perception.segmenter=color does without)"
                )

    def observe(self, obs: Observation) -> Observation:
        """Estimate every object keypoint from the frames (fixed and given ones pass through).

        A keypoint on an object the world gives (``frames["given"][OBJECT]``, its position
        [m]: a goal marker hidden from the cameras whose place the task states) is that
        position (plus its ``offset``, unturned), like a fixed keypoint: age 0, confidence 1,
        never segmented and never required to be seen; it counts in no keypoint error.

        Raises:
            GocError: The observation has no camera frames, or the segmenter cannot use
                them (``sim``: a camera without segmentation image, an object without id;
                ``color``: an object without colour, or one the first frame does not show).
        """
        if self.task is None:
            raise GocError("perception=rgbd: reset(task) first")
        given = given_positions(obs.frames)
        self.given.update(given)
        bodies = self._bodies(obs, [n for n in self._objects() if n not in given])
        out, conf, err = {}, {}, {}
        for k, spec in self.task.keypoints.items():
            if spec.object is None or spec.object in given:
                pos = obs.keypoints.get(k) if spec.object is None else given[spec.object]
                if pos is not None:
                    out[k], conf[k] = self._point(spec, np.asarray(pos, float)), 1.0
                continue
            if spec.object not in bodies:
                continue
            centre, conf[k] = bodies[spec.object]
            out[k] = self._point(spec, centre)
            if k in obs.keypoints:
                err[k] = float(np.linalg.norm(out[k] - np.asarray(obs.keypoints[k], float)))
        self.errors.append(err)
        return dataclasses.replace(
            obs, keypoints=out, keypoint_age=dict.fromkeys(out, 0.0), keypoint_confidence=conf
        )

    def _objects(self) -> list[str]:
        """The task's objects that carry keypoints, in keypoint order."""
        assert self.task is not None
        return list(dict.fromkeys(s.object for s in self.task.keypoints.values() if s.object))

    def _point(self, spec: KeypointSpec, centre: np.ndarray) -> np.ndarray:
        """Keypoint ``spec``'s position [m] on its body at ``centre`` [m] (its yaw, 0 unseen).

        A fixed keypoint (no object) is ``centre`` itself.
        """
        if spec.object is None or spec.offset is None:
            return centre
        return body_point(centre, self.yaw.get(spec.object, 0.0), spec.offset)

    def _bodies(self, obs: Observation, names: list[str]) -> dict[str, tuple[np.ndarray, float]]:
        """Body -> (centre [m], confidence) of the bodies ``names`` observed in ``obs``.

        Bodies without a size from the task or the world are measured first
        (:meth:`_measure`, until :data:`MEASURE_SAMPLES` views).
        """
        frames = obs.frames
        self._check_frames(frames, names)
        infos = self._infos(frames, names)
        masks = self.segmenter.segment(frames, infos, dict(self.last))
        bodies = {}
        grips, closed = self._tilted_grips(obs), self._closed_grips(obs)
        self.frame += 1
        for name in names:
            if self.used[name][1] in ("none", "measured") and (
                len(self.views.get(name, [])) < MEASURE_SAMPLES
            ):
                half = self._measure(frames, name, masks, obs)
                if half is not None:
                    infos[name] = dataclasses.replace(infos[name], half=half)
                    self.used[name] = (half, "measured")
            found = self._body(frames, name, infos[name], masks, (grips, closed))
            if found is not None:
                bodies[name] = found
                self._keep_face(name, found[0], infos[name].half)
        return bodies

    def _keep_face(self, name: str, centre: np.ndarray, half: np.ndarray | None) -> None:
        """Record the top face of body ``name`` of known size, a support for a size view."""
        if half is None:
            return
        face = FaceMeasure(
            float(centre[2] + half[2]),
            self.yaw.get(name, 0.0),
            np.asarray(centre[:2], float),
            np.asarray(half[:2], float),
            0,
        )
        self.faces[name] = (self.frame, face)

    def _measure(
        self,
        frames: Mapping[str, Any],
        name: str,
        masks: Mapping[str, Mapping[str, Mask]],
        obs: Observation,
    ) -> np.ndarray | None:
        """One size view of body ``name`` (:mod:`goc_framework.perception.sizes`) if good.

        A good view: no other body on it (:meth:`_under_another`); at least
        :data:`MIN_FACE_POINTS` top-face points from the cameras that see the body whole
        (:func:`~goc_framework.perception.sizes.hidden`: not cut by the image border or by
        something in front); :data:`FULL_VIEW` of the most pixels seen; no gripper within
        :data:`MEASURE_REACH` of the body's points (held, or hiding part of it); and the
        face where the last frame saw it (within :data:`REST`: at rest). The support is
        the top of another body under the face's centre (its face seen in this frame or the
        last, at least :data:`~goc_framework.perception.sizes.BELOW_TOP` lower), else the
        surface around the body. The body's size is the median of its views so far; after
        :data:`MEASURE_SAMPLES` views it is kept for the episode (bodies are rigid).

        Returns:
            The body's measured half extents [m] when this frame gave a view, else ``None``.
        """
        own = {cam: m[name].pixels for cam, m in masks.items() if name in m}
        taken: dict[str, np.ndarray] = {}
        for cam, per in masks.items():
            for mask in per.values():
                taken[cam] = mask.pixels if cam not in taken else taken[cam] | mask.pixels
        cams = frames["cameras"]
        total = sum(int((m & (cams[c]["depth"] > 0)).sum()) for c, m in own.items() if c in cams)
        seen = self._points(frames, {c: m[name] for c, m in masks.items() if name in m})
        coarse = measure_face(seen, None, self.top_band) if len(seen) >= self.min_pixels else None
        if coarse is None:
            return None
        self.faces[name] = (self.frame, coarse)  # a support for others, even half hidden
        if self._under_another(name, coarse):
            return None
        pts, steps, surface = view_points(cams, own, taken)
        if len(pts) < self.min_pixels:
            return None
        face = measure_face(pts, steps, self.top_band)
        if face is None:
            return None
        prev = self.probe.get(name)
        self.probe[name] = face
        grips = np.asarray(obs.q, float).reshape(-1, 4)[:, :3]
        lo, hi = pts.min(axis=0) - MEASURE_REACH, pts.max(axis=0) + MEASURE_REACH
        near = bool(np.any(np.all((grips >= lo) & (grips <= hi), axis=1)))
        best = max(self.best.get(name, 0), total)
        if near or face.count < MIN_FACE_POINTS or total < FULL_VIEW * best:
            return None
        if prev is None or not _at_rest(prev, face):
            return None
        below = [
            f.top
            for f in self._recent_faces(name)
            if f.contains(face.centre, 0.002) and f.top < face.top - BELOW_TOP
        ]
        support = max(below) if below else surface_height(face, surface)
        if support is None:
            return None
        self.views.setdefault(name, []).append(box_half(face, support))
        if name not in self.measured:
            self.last.pop(name, None)  # the mean's estimate: the face starts afresh
            self.yaw.pop(name, None)
        self.measured[name] = fuse(self.views[name])
        return self.measured[name]

    def _recent_faces(self, name: str) -> list[FaceMeasure]:
        """The top faces of the bodies other than ``name`` seen this frame or the last."""
        return [f for n, (k, f) in self.faces.items() if n != name and k >= self.frame - 1]

    def _under_another(self, name: str, face: FaceMeasure) -> bool:
        """Whether another body stands on body ``name`` (``face``: its top face, all views).

        On it: the other's face is at least ``BELOW_TOP`` higher and its centre within the
        rectangle of ``face`` grown by the other's larger half extent (the faces overlap).
        Such a body hides part of the face, whose edges no longer give its size.
        """
        return any(
            f.top > face.top + BELOW_TOP and face.contains(f.centre, float(np.max(f.half_xy)))
            for f in self._recent_faces(name)
        )

    def _tilted_grips(self, obs: Observation) -> np.ndarray:
        """``(G, 3)`` positions [m] of the closed grippers with ``|theta| > max_grip_tilt``."""
        q = np.asarray(obs.q, float).reshape(-1, 4)
        closed = np.asarray(obs.gripper_closed, bool).reshape(-1)
        tilted = closed & (np.abs(q[:, 3]) > self.max_grip_tilt)
        return q[tilted, :3]

    @staticmethod
    def _closed_grips(obs: Observation) -> np.ndarray:
        """``(G, 3)`` positions [m] of the closed grippers."""
        q = np.asarray(obs.q, float).reshape(-1, 4)
        return q[np.asarray(obs.gripper_closed, bool).reshape(-1), :3]

    @staticmethod
    def _in_grip(pts: np.ndarray, grips: np.ndarray) -> bool:
        """Whether a gripper of ``grips`` ``(G, 3)`` [m] is in the box around ``pts``.

        The box is the points' bounding box grown by :data:`GRIP_REACH` on every side.
        """
        if not len(grips):
            return False
        lo, hi = pts.min(axis=0) - GRIP_REACH, pts.max(axis=0) + GRIP_REACH
        return bool(np.any(np.all((grips >= lo) & (grips <= hi), axis=1)))

    def _body(
        self,
        frames: Mapping[str, Any],
        name: str,
        info: ObjectInfo,
        masks: Mapping[str, Mapping[str, Mask]],
        grips: tuple[np.ndarray, np.ndarray],
    ) -> tuple[np.ndarray, float] | None:
        """Body ``name``'s centre [m] and confidence this frame, or ``None`` (not observed).

        ``grips``: the positions ``(G, 3)`` [m] of the closed grippers tilted past
        ``max_grip_tilt`` (:meth:`_tilted_grips`) and of every closed one. A body one of the
        first holds (:meth:`_in_grip`) is not observed; one any closed gripper holds is
        observed only where its visible points pin its centre (:meth:`_centre`).
        """
        own = {cam: m[name] for cam, m in masks.items() if name in m}
        pts = self._points(frames, own)
        if len(pts) < self.min_pixels or self._in_grip(pts, grips[0]):
            return None
        self.best[name] = max(self.best.get(name, 0), len(pts))
        if len(pts) < self.min_visible * self.best[name]:
            return None
        seen = len(pts) / self.best[name]
        pin = self._pin(frames, own) if self._in_grip(pts, grips[1]) else None
        centre = self._centre(name, pts, info.half, seen, pin)
        if centre is None:
            return None
        quality = [m.confidence for m in own.values() if m.pixels.any()]
        return centre, seen * (min(quality) if quality else 1.0)

    def summary(self) -> dict[str, Any]:
        """Keypoint error against the world's truth [m]: per cycle, overall and per keypoint.

        See :func:`goc_framework.perception.keypoint_errors.keypoint_error_stats`; ``segmenter``
        names the segmenter, ``size_source`` (object -> ``task``, ``world``, ``measured`` or
        ``none``) where each body's size came from at the last frame and ``half_m`` (object
        -> ``[h_x, h_y, h_z]`` [m] or ``None``) the size used, ``given`` the objects the world
        gave in some frame (``frames["given"]``).
        """
        return {
            "segmenter": self.segmenter.name,
            **keypoint_error_stats(self.errors),
            "given": sorted(self.given),
            "size_source": {n: source for n, (_, source) in self.used.items()},
            "half_m": {
                n: None if half is None else [float(v) for v in half]
                for n, (half, _) in self.used.items()
            },
        }


def given_positions(frames: Mapping[str, Any] | None) -> dict[str, np.ndarray]:
    """Object -> position ``(3,)`` [m] the world gives (``frames["given"]``; none without it).

    Raises:
        GocError: A given position is not three finite numbers.
    """
    out = {}
    for name, pos in dict((frames or {}).get("given") or {}).items():
        p = np.asarray(pos, float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise GocError(
                f"perception=rgbd: frames['given'][{name!r}] must be a position [x, y, z] "
                f"[m]; got {pos!r}"
            )
        out[str(name)] = p
    return out


def _at_rest(prev: FaceMeasure, face: FaceMeasure) -> bool:
    """Whether a face seen in two frames stayed put: centre, top and extents within REST."""
    moved = max(
        float(np.max(np.abs(prev.centre - face.centre))),
        abs(prev.top - face.top),
        float(np.max(np.abs(np.sort(prev.half_xy) - np.sort(face.half_xy)))),
    )
    return moved <= REST

"""A box's half extents measured from RGB-D points: its top face and what it stands on.

``perception=rgbd`` needs a box's half extents ``h`` [m] to locate it by its top face
(:mod:`goc_framework.perception.rgbd`). Where neither the task file nor the world gives
them, one view of an upright box at rest measures them:

- **Top face.** Of the body's points ``p`` (the cameras that see it whole), the top band:
  the points within ``band`` [m] below ``z_top``, the highest point of the highest ``z``
  window of ``band`` that holds at least half as many points as the fullest one
  (:func:`top_band`; stray points above the face are few), as
  :func:`~goc_framework.perception.rgbd.top_face` takes the band.
- **Extents across.** In the face's own yaw ``psi`` (the smallest rectangle around the
  band's ``x, y``, :func:`face_yaw`) the band's points ``u``
  span ``[min u, max u]`` per axis. A pixel is the body's where its centre ray hits it, so
  the outermost pixel centres lie inside the true edge, by up to a pixel's footprint
  along the axis, ``w_e = |e . J_u| + |e . J_v|`` with ``J_u``, ``J_v`` the moves [m] on
  the face's plane of one pixel step in ``u`` and ``v`` (:func:`plane_steps`): each
  extreme is moved out by :func:`edge_gap` (half a footprint for an edge along the pixel
  grid, less where the edge pixels' insets spread), and ``h_e`` is half the span.
- **Height.** ``h_z = (z_top - z_s) / 2`` above the support ``z_s``: the top of another
  body under the face's centre when stacked (the caller finds it), else the surface
  around: pixels of no tracked body whose points lie outside the face's rectangle by
  ``RING`` and ``z`` below the face (:func:`surface_height`: the densest 2 mm of their
  ``z``, so a robot link in the ring does not count).

Several such measurements are fused by their median (:func:`fuse`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from goc_framework.perception.pose import rot2

RING = (0.004, 0.03)
"""Surface points lie this far [m] (Chebyshev distance) outside a face's rectangle."""
SURFACE_WINDOW = 0.002
"""Width [m] of the ``z`` window of the surface points that makes the support."""
MIN_SURFACE = 12
"""Fewest surface points that make a support height."""
BELOW_TOP = 0.006
"""A support lies at least this far [m] below the face it supports."""
OCCLUDER_STEP = 0.02
"""How much nearer [m] than a body's pixel a pixel beside it is to hide part of the body."""


@dataclasses.dataclass(frozen=True)
class FaceMeasure:
    """One view's top face of a box, before its height is known.

    Attributes:
        top: ``z_top`` [m].
        yaw: The face's yaw ``psi`` [rad].
        centre: ``(2,)`` the face rectangle's centre ``x, y`` [m].
        half_xy: ``(2,)`` its half extents along the face's axes [m].
        count: How many points the band holds.
    """

    top: float
    yaw: float
    centre: np.ndarray
    half_xy: np.ndarray
    count: int

    def outside(self, xy: np.ndarray) -> np.ndarray:
        """``(N,)`` Chebyshev distance [m] of points ``xy`` ``(N, 2)`` outside the rectangle."""
        uv = np.abs((xy - self.centre) @ rot2(self.yaw)) - self.half_xy
        return np.max(uv, axis=1)

    def contains(self, xy: np.ndarray, margin: float = 0.0) -> bool:
        """Whether the point ``xy`` ``(2,)`` [m] lies in the rectangle grown by ``margin``."""
        return bool(self.outside(np.asarray(xy, float)[None, :2])[0] <= margin)


def densest_window(values: np.ndarray, span: float) -> np.ndarray:
    """``(N,)`` bool: which ``values`` ``(N,)`` lie in a window ``[a, a + span]`` holding the most.

    Where several windows hold that many values, the values of any of them. (A window with
    the most values can slide up to its lowest value without losing one, so the windows
    starting at a value are the only ones to count.)
    """
    values = np.asarray(values, float)
    order = np.argsort(values)
    v = values[order]
    end = np.searchsorted(v, v + span, side="right")  # [v_i, v_i + span] holds v_i .. v_end-1
    count = end - np.arange(len(v))
    starts = np.flatnonzero(count == count.max()) if len(v) else np.zeros(0, int)
    marks = np.zeros(len(v) + 1, int)
    np.add.at(marks, starts, 1)
    np.add.at(marks, end[starts], -1)
    keep = np.empty(len(v), bool)
    keep[order] = np.cumsum(marks[:-1]) > 0
    return keep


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


def top_band(z: np.ndarray, band: float, share: float = 0.5) -> np.ndarray:
    """``(N,)`` bool: the top face's points, within ``band`` [m] below its highest one.

    The face's highest point ``z_top``: the highest point of the highest ``z`` window of
    ``band`` that holds at least ``share`` of the most points any such window holds
    (windows start at a point's ``z``; a few stray points above are no face).
    """
    z = np.asarray(z, float)
    if not len(z):
        return np.zeros(0, bool)
    v = np.sort(z)
    end = np.searchsorted(v, v + band, side="right")
    count = end - np.arange(len(v))
    start = int(np.flatnonzero(count >= share * count.max())[-1])
    top = v[end[start] - 1]
    return (z >= top - band) & (z <= top)


def plane_steps(
    points: np.ndarray, depth: np.ndarray, intrinsic: np.ndarray, extrinsic: np.ndarray
) -> np.ndarray:
    """``(N, 2, 2)`` [m]: per point, the ``x, y`` moves on its horizontal plane per pixel.

    For a point ``p`` at depth ``d`` seen from the camera centre ``o``, one pixel step in
    ``u`` moves the ray by ``a = R_0 / f_x`` per unit depth (``R_0`` the extrinsic's first
    row) and the point on the plane ``z = p_z`` by ``J_u = d (a - a_z (p - o) / (p_z - o_z))``;
    likewise ``J_v`` with ``R_1 / f_y``. Column ``k`` of each ``(2, 2)`` is ``J_u``, ``J_v``.

    Args:
        points: ``(N, 3)`` world points [m].
        depth: ``(N,)`` their depths [m].
        intrinsic: ``K`` ``(3, 3)``.
        extrinsic: World -> camera ``[R | t]`` ``(3, 4)``.
    """
    rot, trans = extrinsic[:, :3], extrinsic[:, 3]
    eye = -rot.T @ trans
    ray = points - eye
    dz = ray[:, 2:3]
    dz = np.where(np.abs(dz) < 1e-9, 1e-9, dz)
    steps = []
    for row, focal in ((0, intrinsic[0, 0]), (1, intrinsic[1, 1])):
        a = rot[row] / focal
        move = depth[:, None] * (a[None, :] - a[2] * ray / dz)
        steps.append(move[:, :2])
    return np.stack(steps, axis=2)


def edge_gap(u: np.ndarray, width: np.ndarray) -> float:
    """How far [m] the true edge lies beyond the outermost of the points ``u`` ``(N,)`` [m].

    The pixels within a footprint ``w`` (``width`` ``(N,)`` [m] along the axis, that of the
    outermost point) of the outermost one are the edge's; their insets ``u_max - u``
    spread over ``[0, r]``. A pixel counts where its centre lies on the face, so the
    next centres out lie about ``w - r`` beyond ``u_max`` and the edge between, at
    ``(w - r) / 2``: half a footprint where the edge runs along the pixel grid (``r = 0``),
    little where the pixels' phases fill the footprint (an oblique edge, two cameras).
    """
    i = int(np.argmax(u))
    w = float(width[i])
    spread = float(u[i] - u[u > u[i] - w].min())
    return max(w - spread, 0.0) / 2


def measure_face(
    points: np.ndarray,
    steps: np.ndarray | None,
    band: float,
    yaw: float | None = None,
) -> FaceMeasure | None:
    """The top face of a box from its points (module docstring), or ``None`` (too few).

    Args:
        points: ``(N, 3)`` the body's points [m].
        steps: ``(N, 2, 2)`` their :func:`plane_steps` [m], or ``None`` (no edge correction).
        band: Thickness of the top band [m].
        yaw: The face's yaw ``psi`` [rad]; from the smallest rectangle when ``None``.
    """
    keep = top_band(points[:, 2], band)
    if keep.sum() < 3:
        return None
    xy, top = points[keep, :2], float(points[keep, 2].max())
    psi = face_yaw(xy, np.ones(3)) if yaw is None else float(yaw)
    axes = rot2(psi)
    uv = xy @ axes
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    if steps is not None:
        width = np.abs(np.einsum("ik,nij->nkj", axes, steps[keep])).sum(axis=2)
        for k in range(2):
            lo[k] -= edge_gap(-uv[:, k], width[:, k])
            hi[k] += edge_gap(uv[:, k], width[:, k])
    mid = (lo + hi) / 2
    return FaceMeasure(top, psi, axes @ mid, (hi - lo) / 2, int(keep.sum()))


def surface_height(face: FaceMeasure, surface: np.ndarray) -> float | None:
    """The support height ``z_s`` [m] around ``face`` from the points ``surface`` ``(M, 3)``.

    The points of no tracked body within :data:`RING` outside the face's rectangle and at
    least :data:`BELOW_TOP` below it; of those the densest :data:`SURFACE_WINDOW` of ``z``,
    its median. ``None`` with fewer than :data:`MIN_SURFACE` points.
    """
    if not len(surface):
        return None
    out = face.outside(surface[:, :2])
    near = (out > RING[0]) & (out < RING[1]) & (surface[:, 2] < face.top - BELOW_TOP)
    z = surface[near, 2]
    if len(z) < MIN_SURFACE:
        return None
    return float(np.median(z[densest_window(z, SURFACE_WINDOW)]))


def box_half(face: FaceMeasure, support: float) -> np.ndarray:
    """Half extents ``h`` ``(3,)`` [m]: ``h_x >= h_y`` across, ``h_z = (z_top - z_s) / 2``."""
    across = np.sort(face.half_xy)[::-1]
    return np.array([across[0], across[1], (face.top - support) / 2])


def fuse(halves: Iterable[np.ndarray]) -> np.ndarray:
    """The per-axis median ``(3,)`` [m] of several measured half extents."""
    return np.median(np.stack(list(halves)), axis=0)


def hidden(
    mask: np.ndarray, depth: np.ndarray, step: float = OCCLUDER_STEP, reach: int = 2
) -> bool:
    """Whether a camera sees the body of ``mask`` cut: by the image border or an occluder.

    Cut by an occluder: a pixel up to ``reach`` pixels from the mask along a row or a
    column, not in it, whose depth is ``step`` [m] or more nearer than the mask pixel it
    is counted from (a gripper in front, a body on top; ``reach`` 2 steps over a pixel a
    colour segmenter left out at the edge).
    """
    if mask[:reach].any() or mask[-reach:].any() or mask[:, :reach].any() or mask[:, -reach:].any():
        return True
    for axis in (0, 1):
        for shift in (*range(1, reach + 1), *range(-reach, 0)):
            near = np.roll(mask, shift, axis=axis) & ~mask  # ``shift`` from a mask pixel
            beside = np.roll(depth, shift, axis=axis)  # that mask pixel's depth
            if np.any(near & (depth > 0) & (depth < beside - step)):
                return True
    return False


def ring_pixels(mask: np.ndarray, grow: float = 0.6, pad: int = 6) -> tuple[slice, slice]:
    """The image window ``(rows, cols)`` around ``mask``'s pixels, grown by ``grow`` + ``pad``."""
    rows, cols = np.nonzero(mask)
    h, w = mask.shape
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    dr, dc = int(grow * (r1 - r0)) + pad, int(grow * (c1 - c0)) + pad
    return slice(max(r0 - dr, 0), min(r1 + dr, h)), slice(max(c0 - dc, 0), min(c1 + dc, w))


def camera_points(
    cam: Mapping[str, Any], mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(points (N, 3) [m], depth (N,) [m], pixel index (N, 2) (row, col))`` of a mask."""
    depth = np.asarray(cam["depth"], float)
    v, u = np.nonzero(mask & (depth > 0))
    d = depth[v, u]
    k, ext = np.asarray(cam["intrinsic"], float), np.asarray(cam["extrinsic"], float)
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    local = np.stack([(u + 0.5 - cx) * d / fx, (v + 0.5 - cy) * d / fy, d], axis=1)
    world = (local - ext[:, 3]) @ ext[:, :3]
    return world, d, np.stack([v, u], axis=1)


def view_points(
    cameras: Mapping[str, Mapping[str, Any]],
    own: Mapping[str, np.ndarray],
    others: Mapping[str, np.ndarray],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A body's points, their :func:`plane_steps` and the surface points around it.

    Args:
        cameras: Camera name -> frame (``depth``, ``intrinsic``, ``extrinsic``).
        own: Camera name -> the body's mask.
        others: Camera name -> the union of every tracked body's mask.

    Returns:
        ``(points (N, 3), steps (N, 2, 2), surface (M, 3))`` [m] of the cameras that see the
        body whole (not :func:`hidden`); the surface points are the pixels of no tracked
        body in a window around the body's mask.
    """
    pts, steps, surface = [], [], []
    for name, mask in own.items():
        if name not in cameras or not mask.any():
            continue
        cam = cameras[name]
        if hidden(mask, np.asarray(cam["depth"], float)):
            continue
        p, d, _ = camera_points(cam, mask)
        k, ext = np.asarray(cam["intrinsic"], float), np.asarray(cam["extrinsic"], float)
        pts.append(p)
        steps.append(plane_steps(p, d, k, ext))
        rows, cols = ring_pixels(mask)
        window = np.zeros_like(mask, bool)
        window[rows, cols] = True
        taken = others.get(name)
        free = window & ~mask if taken is None else window & ~taken & ~mask
        surface.append(camera_points(cam, free)[0])
    if not pts:
        return np.zeros((0, 3)), np.zeros((0, 2, 2)), np.zeros((0, 3))
    return np.concatenate(pts), np.concatenate(steps), np.concatenate(surface)

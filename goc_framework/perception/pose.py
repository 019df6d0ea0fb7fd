"""Body poses from a top view: the yaw of a box with a handle, and points fixed in a body.

A point with an object-frame ``offset`` ``o`` [m] of an upright body at centre ``c`` [m]
with yaw ``psi`` [rad] lies at ``p = c + R_z(psi) o``.

A box's top face gives its yaw only modulo ``pi/2`` (a square) or ``pi`` (a rectangle); a
handle breaks the symmetry. For a box of half extents ``h`` whose handle (centre ``m``,
half extents ``g`` in the box frame) sticks out along axis ``a`` with sign ``sigma``, the
yaw is the ``psi`` of a grid over ``[0, 2 pi)`` that leaves the fewest top-view points
``u = R(psi)^T xy`` outside the footprint ``|u - c| <= h`` union ``|u - c - m| <= g``
(within ``tol``), where the centre follows from the points at that ``psi``: across the
handle axis the middle of their extent, along it ``sigma c_a = min(sigma u_a) + h_a``
(the wall opposite the handle). Ties go to the yaw nearest the previous one; on the
refining grid around the best, to the yaw whose box around the points ``u`` is smallest
(the body and its handle are a box-aligned shape).
"""

from __future__ import annotations

import numpy as np

from goc_framework.model.scene import HANDLE_SIDES, ObjectSpec

YAW_STEPS = 180
"""Grid of the handle yaw search over a full turn (2 degrees)."""
TRACK_WINDOW = np.deg2rad(30.0)
"""With a previous yaw, the search keeps within this of it [rad] (occlusion cannot flip it)."""
REFINE_STEP = np.deg2rad(0.25)
"""Step of the refining grid around the best yaw of the coarse one [rad]."""


def rot2(psi: float) -> np.ndarray:
    """The 2-D rotation by ``psi`` [rad]."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s], [s, c]])


def rotz(psi: float) -> np.ndarray:
    """The rotation ``R_z(psi)`` [rad] about the world ``z`` axis ``(3, 3)``."""
    out = np.eye(3)
    out[:2, :2] = rot2(psi)
    return out


def body_point(centre: np.ndarray, yaw: float, offset: np.ndarray) -> np.ndarray:
    """``p = c + R_z(psi) o`` [m] of an upright body's point at ``offset`` ``o`` [m]."""
    return np.asarray(centre, float) + rotz(yaw) @ np.asarray(offset, float)


def wrap(angle: np.ndarray | float) -> np.ndarray:
    """Angles [rad] wrapped into ``(-pi, pi]``."""
    return np.pi - np.mod(np.pi - np.asarray(angle, float), 2 * np.pi)


def handle_pose(
    xy: np.ndarray,
    spec: ObjectSpec,
    prior: float | None = None,
    tol: float = 0.004,
    prior_centre: np.ndarray | None = None,
) -> tuple[float, np.ndarray]:
    """Yaw ``psi`` [rad] and centre ``(x, y)`` [m] of a box with a handle from top-view points.

    See the module docstring; ``xy`` is ``(N, 2)`` [m], ``prior`` the last yaw and
    ``prior_centre`` the last centre [m]. The grid of :data:`YAW_STEPS` over the full turn
    (within :data:`TRACK_WINDOW` of ``prior`` when given) is refined around its best yaw by
    a grid of :data:`REFINE_STEP`. Without a handle on
    ``spec`` the problem has no answer; the caller uses the top face's yaw.
    """
    coarse = np.arange(YAW_STEPS) * (2 * np.pi / YAW_STEPS)
    if prior is not None:  # a body turns little between frames: never a flip to its back
        coarse = coarse[np.abs(wrap(coarse - prior)) <= TRACK_WINDOW]
    psi, _ = _best_yaw(xy, spec, coarse, prior, tol, prior_centre)
    span = np.pi / YAW_STEPS
    fine = psi + np.arange(-span, span + REFINE_STEP / 2, REFINE_STEP)
    psi, centre = _best_yaw(xy, spec, fine, psi, tol, prior_centre)
    return float(wrap(psi)), centre


def _centres(
    u: np.ndarray, spec: ObjectSpec, psi: np.ndarray, prior_centre: np.ndarray | None
) -> np.ndarray:
    """Box-frame centres ``(len(psi), 2)`` [m] consistent with the points ``u`` at each yaw.

    Every visible point bounds the centre: across the handle axis to
    ``[max u_o - h_o, min u_o + h_o]``, along it (``s = sigma u_a``) to
    ``[max s - h_a - L, min s + h_a]`` with ``L`` the handle's length (the wall opposite
    the handle and the handle's tip). Of that box, the point nearest the prior centre (a far
    wall or a handle tip hidden by a hand or a cup widens the box instead of moving the
    estimate); without one, across the middle and along the far wall's bound.
    """
    handle = spec.handle_box()
    assert handle is not None
    half = np.asarray(spec.half, float)
    axis, sign = HANDLE_SIDES[spec.handle_side]
    other = 1 - axis
    length = 2.0 * float(handle[1][axis])
    su = sign * u[..., axis]
    lo = np.empty((len(psi), 2))
    hi = np.empty((len(psi), 2))
    lo[:, other], hi[:, other] = (
        u[..., other].max(axis=0) - half[other],
        u[..., other].min(axis=0) + half[other],
    )
    lo[:, axis], hi[:, axis] = su.max(axis=0) - half[axis] - length, su.min(axis=0) + half[axis]
    low, high = np.minimum(lo, hi), np.maximum(lo, hi)
    if prior_centre is None:
        centre = (low + high) / 2
        centre[:, axis] = hi[:, axis]  # the far wall: a held handle's tip is often hidden
    else:
        c, s = np.cos(psi), np.sin(psi)
        px, py = float(prior_centre[0]), float(prior_centre[1])
        p = np.stack([px * c + py * s, -px * s + py * c], axis=-1)
        p[:, axis] *= sign
        centre = np.clip(p, low, high)
    centre[:, axis] *= sign
    return centre


def _best_yaw(
    xy: np.ndarray,
    spec: ObjectSpec,
    psi: np.ndarray,
    prior: float | None,
    tol: float,
    prior_centre: np.ndarray | None = None,
) -> tuple[float, np.ndarray]:
    """Of the yaws ``psi`` [rad], the one leaving fewest points off the footprint; its centre."""
    handle = spec.handle_box()
    assert handle is not None, "handle_pose needs a spec with a handle"
    m, g = handle
    c, s = np.cos(psi), np.sin(psi)
    u = np.stack([xy[:, :1] * c + xy[:, 1:2] * s, -xy[:, :1] * s + xy[:, 1:2] * c], axis=-1)
    centre = _centres(u, spec, psi, prior_centre)
    half = np.asarray(spec.half, float)
    rel = u - centre[None]
    in_body = np.all(np.abs(rel) <= half[:2] + tol, axis=-1)
    in_handle = np.all(np.abs(rel - m[:2]) <= g[:2] + tol, axis=-1)
    outside = np.sum(~(in_body | in_handle), axis=0)
    area = np.ptp(u[..., 0], axis=0) * np.ptp(u[..., 1], axis=0)
    best = np.flatnonzero(outside == outside.min())
    if len(best) > 1 and prior is not None and np.ptp(psi) > 2 * REFINE_STEP * 10:
        # the coarse grid: of equally good yaws, the one nearest the last
        k = int(best[np.argmin(np.abs(wrap(psi[best] - prior)))])
    else:  # ties within a refining window: the tightest box around the points
        k = int(best[np.argmin(area[best])])
    return float(psi[k]), rot2(float(psi[k])) @ centre[k]


def off_handle(
    xy: np.ndarray, centre: np.ndarray, yaw: float, spec: ObjectSpec, tol: float = 0.002
) -> np.ndarray:
    """``(N,)`` bool: which points of ``xy`` ``(N, 2)`` [m] lie off the body's handle.

    In the box frame of the body at ``centre`` [m] with yaw ``psi`` [rad] a handle point lies
    beyond the wall it sticks out of: ``sigma (u_a - c_a) > h_a + tol``. Every point is off
    the handle of a body without one.
    """
    if spec.handle_box() is None:
        return np.ones(len(xy), bool)
    axis, sign = HANDLE_SIDES[spec.handle_side]
    uv = (xy - np.asarray(centre, float)[:2]) @ rot2(yaw)
    return sign * uv[:, axis] <= float(spec.half[axis]) + tol


def without_handle(
    xy: np.ndarray, centre: np.ndarray, yaw: float, spec: ObjectSpec, tol: float = 0.002
) -> np.ndarray:
    """The points of ``xy`` ``(N, 2)`` [m] off the handle (:func:`off_handle`)."""
    return xy[off_handle(xy, centre, yaw, spec, tol)]


def symmetric_yaw(yaw: float, prior: float | None, period: float) -> float:
    """Of ``yaw + k period`` [rad], the one nearest ``prior`` (nearest 0 without one)."""
    ref = 0.0 if prior is None else float(prior)
    k = np.round((ref - yaw) / period)
    return float(wrap(yaw + k * period))

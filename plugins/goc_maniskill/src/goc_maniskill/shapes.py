"""An actor's size from its collision shapes: the axis-aligned box around them in its frame.

Each collision shape ``s`` of an actor has a local pose ``(R_s, t_s)`` (shape -> actor
frame); a point ``x`` of the shape lies at ``R_s x + t_s`` in the actor frame. The box
``[lo, hi]`` around every shape gives the half extents ``h = (hi - lo) / 2`` [m] and the
box's centre ``(hi + lo) / 2`` [m] in the actor frame (0 for a body built around its
centre, as ManiSkill's cubes and spheres are). Per shape (SAPIEN 3, PhysX conventions:
capsules and cylinders lie along their local ``x``):

- box of half size ``b``: its 8 corners ``(+-b_x, +-b_y, +-b_z)``;
- sphere of radius ``r``: ``t_s +- r`` on every axis;
- capsule of radius ``r``, half length ``l``: the spheres at ``t_s +- l R_s e_x``;
- cylinder of radius ``r``, half length ``l``: its end discs at ``t_s +- l R_s e_x``, of
  normal ``n = R_s e_x``, reach ``r sqrt(1 - n_i^2)`` along axis ``i``;
- convex or triangle mesh of scale ``k``: its vertices ``k * v``.

Planes (unbounded) and unknown shapes are left out. An actor without collision shapes (a
visual-only marker such as a goal region) is measured the same way on its visual shapes,
which SAPIEN describes alike.

``perception=rgbd`` treats ``h`` as the extents of an upright box (``z`` up, turned about
``z`` only). :func:`upright_half` gives them for an actor whose body frame is tilted (a
target disc built along its local ``x`` and turned to lie flat): with the actor's
rotation ``R`` and its yaw ``psi``, the tilt ``T = R_z(psi)^T R`` maps the box into the
upright frame, where its half extents are ``|T| h`` (element-wise absolute value).
"""

from __future__ import annotations

from typing import Any

import numpy as np

BOX_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
"""The 8 corners of the unit box ``[-1, 1]^3``."""


def quat_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix ``(3, 3)`` of the unit quaternion ``q = (w, x, y, z)`` (SAPIEN order)."""
    w, x, y, z = (float(c) for c in np.asarray(q, float) / np.linalg.norm(q))
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _pose(shape: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(R_s, t_s)``: the shape's local pose (shape -> actor frame)."""
    pose = shape.get_local_pose()
    return quat_matrix(np.asarray(pose.q, float)), np.asarray(pose.p, float)


def shape_bounds(shape: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """``(lo, hi)`` ``(3,)`` [m]: the box around one collision shape in the actor frame.

    ``None`` for a plane or a shape of unknown kind (see the module docstring).
    """
    kind = type(shape).__name__
    rot, t = _pose(shape)
    if kind.endswith("Box"):
        pts = (BOX_CORNERS * np.asarray(shape.get_half_size(), float)) @ rot.T + t
        return pts.min(axis=0), pts.max(axis=0)
    if kind.endswith("Sphere"):
        r = float(shape.get_radius())
        return t - r, t + r
    if kind.endswith("Capsule") or kind.endswith("Cylinder"):
        r, half_length = float(shape.get_radius()), float(shape.get_half_length())
        axis = rot[:, 0]
        ends = np.stack([t - half_length * axis, t + half_length * axis])
        reach = np.full(3, r) if kind.endswith("Capsule") else r * np.sqrt(1 - axis**2)
        return ends.min(axis=0) - reach, ends.max(axis=0) + reach
    if kind.endswith("Mesh"):
        if hasattr(shape, "get_vertices"):
            vertices = np.asarray(shape.get_vertices(), float).reshape(-1, 3)
        else:  # a visual mesh: its parts' vertices
            parts = [np.asarray(p.get_vertices(), float).reshape(-1, 3) for p in shape.get_parts()]
            vertices = np.concatenate(parts) if parts else np.zeros((0, 3))
        if not len(vertices):
            return None
        pts = (vertices * np.asarray(shape.get_scale(), float)) @ rot.T + t
        return pts.min(axis=0), pts.max(axis=0)
    return None


def collision_shapes(actor: Any) -> list[Any]:
    """The collision shapes of a ManiSkill ``Actor`` (its first sub-scene's body)."""
    bodies = getattr(actor, "_bodies", None)
    if bodies:
        return list(bodies[0].get_collision_shapes())
    for component in actor._objs[0].components:
        if hasattr(component, "get_collision_shapes"):
            return list(component.get_collision_shapes())
    return []


def visual_shapes(actor: Any) -> list[Any]:
    """The render shapes of a ManiSkill ``Actor`` (its first sub-scene's entity)."""
    for component in actor._objs[0].components:
        if hasattr(component, "render_shapes"):
            return list(component.render_shapes)
    return []


def _bounds(shapes: list[Any]) -> list[tuple[np.ndarray, np.ndarray]]:
    return [b for b in (shape_bounds(s) for s in shapes) if b is not None]


def actor_box(actor: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """``(half, centre)`` ``(3,)`` [m] of the box around the actor's shapes, in its frame.

    Its collision shapes, else (none bounded) its visual shapes; ``None`` without either.
    """
    bounds = _bounds(collision_shapes(actor)) or _bounds(visual_shapes(actor))
    if not bounds:
        return None
    lo = np.min([b[0] for b in bounds], axis=0)
    hi = np.max([b[1] for b in bounds], axis=0)
    return (hi - lo) / 2, (hi + lo) / 2


def actor_half(actor: Any) -> np.ndarray | None:
    """Half extents ``h`` ``(3,)`` [m] of the actor in its body frame (``None``: unknown)."""
    box = actor_box(actor)
    return None if box is None else box[0]


def upright_half(half: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """Half extents ``|T| h`` ``(3,)`` [m] in the upright frame (module docstring).

    Args:
        half: ``h`` in the body frame [m].
        quat: The body's orientation ``(w, x, y, z)``.
    """
    rot = quat_matrix(quat)
    psi = float(np.arctan2(rot[1, 0], rot[0, 0]))
    c, s = np.cos(psi), np.sin(psi)
    yaw = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.abs(yaw.T @ rot) @ np.asarray(half, float)


def actor_upright_half(actor: Any) -> np.ndarray | None:
    """The actor's :func:`upright_half` at its current pose [m] (``None``: unknown)."""
    half = actor_half(actor)
    if half is None:
        return None
    return upright_half(half, np.asarray(actor.pose.q[0].cpu(), float))

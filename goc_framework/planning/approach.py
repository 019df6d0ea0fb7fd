"""Vertical approach and retreat around gripper nodes (for worlds with physical objects).

A gripper that descends onto a body sideways, or carries one low across the table, sweeps
through whatever stands there. With an approach height ``h > 0`` [m] every grasp and
release waypoint ``W`` of an agent's spline gets a point ``W + (0, 0, h)`` before it (the
approach) and after it (the retreat), so the gripper goes down and comes up vertically.
Right after a gripper node has completed, a lift point straight above the agent takes the
place of that node's retreat (the node is no longer in the path).

The agent stops at these points, so the segments between them and the gripper waypoint are
straight vertical lines (a cubic Hermite segment with both ends at rest is straight). A
point the agent has already passed is left out: an agent inside the column
``|q_xy - W_xy| < r`` between ``W_z`` and ``W_z + h`` is descending (or rising) and goes
straight on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ABOVE = "<above>"
"""Path key of an approach or retreat point."""
LIFT = "<lift>"
"""Path key of the lift point after a completed gripper node."""
COLUMN_RADIUS = 0.015
"""``r``: horizontal radius of the column above a gripper waypoint [m]."""
LIFT_RADIUS = 0.05
"""An agent this close (horizontally) to its last gripper waypoint and below ``h`` above it
still lifts straight up from where it is before going on (pushed aside while low, it must
not sweep sideways through what it just released) [m]."""
_EPS = 1e-3


@dataclass
class AgentRows:
    """One agent's spline: path keys, points ``(N + 1, 4)`` (row 0 = ``q``) and stop flags.

    Attributes:
        keys: Key of every point after row 0 (node ids, or markers such as ``<wait>``).
        points: Spline points, row 0 the agent's configuration.
        stops: Whether the agent is at rest at each point after row 0.
        index: For every row of the input, its row in ``points`` (row 0 -> 0).
    """

    keys: list[str]
    points: np.ndarray
    stops: list[bool]
    index: list[int]


def in_column(q: np.ndarray, w: np.ndarray, h: float, radius: float = COLUMN_RADIUS) -> bool:
    """Whether ``q`` lies in the column of height ``h`` and ``radius`` above waypoint ``w``."""
    horizontal = float(np.linalg.norm(q[:2] - w[:2]))
    return horizontal < radius and w[2] - _EPS <= q[2] <= w[2] + h + _EPS


def lift_point(q: np.ndarray, last_gripper: np.ndarray | None, h: float) -> np.ndarray | None:
    """Straight above ``q`` at ``h`` over the last gripper waypoint, or ``None``.

    An agent below ``h`` above its last completed gripper node, within :data:`LIFT_RADIUS`
    of it horizontally, first rises straight up from where it is (see the module
    docstring); otherwise there is no lift.
    """
    low = last_gripper is not None and q[2] < last_gripper[2] + h - _EPS
    if not (low and in_column(q, last_gripper, h, LIFT_RADIUS)):
        return None
    return np.array([q[0], q[1], last_gripper[2] + h, q[3]])


def with_approach(
    keys: list[str],
    points: np.ndarray,
    stops: list[bool],
    gripper: list[bool],
    height: float,
    last_gripper: np.ndarray | None = None,
) -> AgentRows:
    """Insert approach, retreat and lift points into one agent's spline.

    Args:
        keys: Key of every point after row 0.
        points: ``(N + 1, 4)`` spline points, row 0 the agent's configuration ``q``.
        stops: Stop flag of every point after row 0.
        gripper: Whether each point after row 0 is a gripper node (grasp or release).
        height: ``h`` [m]; ``0`` returns the spline unchanged.
        last_gripper: ``(4,)`` where the agent's last completed gripper node was reached,
            or ``None``.

    Returns:
        The new spline with the map from input rows to output rows.
    """
    pts = np.asarray(points, float)
    if height <= 0.0:
        return AgentRows(list(keys), pts.copy(), list(stops), list(range(len(pts))))
    up = np.array([0.0, 0.0, height, 0.0])
    q = pts[0]
    out_keys: list[str] = []
    out_pts: list[np.ndarray] = [q]
    out_stops: list[bool] = []
    index = [0]

    def add(key: str, point: np.ndarray, stop: bool) -> None:
        if key == ABOVE and np.linalg.norm(out_pts[-1][:3] - point[:3]) < _EPS:
            return  # the previous point is this one already
        out_keys.append(key)
        out_pts.append(point)
        out_stops.append(stop)

    lift = lift_point(q, last_gripper, height)
    if lift is not None:
        add(LIFT, lift, True)
    for i, (key, stop, grip) in enumerate(zip(keys, stops, gripper, strict=True)):
        w = pts[i + 1]
        first = len(out_keys) == 0
        if grip and not (first and in_column(q, w, height)):
            add(ABOVE, w + up, True)
        add(key, w, stop)
        index.append(len(out_pts) - 1)
        if grip:
            add(ABOVE, w + up, True)
    return AgentRows(out_keys, np.asarray(out_pts), out_stops, index)

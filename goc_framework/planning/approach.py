"""Vertical approach and retreat around gripper nodes (for worlds with physical objects): geometry.

A gripper that descends onto a body sideways, or carries one low across the table, sweeps
through whatever stands there. With an approach height ``h > 0`` [m] every grasp and
release waypoint ``W`` of an agent's spline gets a point ``W + (0, 0, h)`` before it (the
approach) and after it (the retreat), so the gripper goes down and comes up vertically.
Right after a gripper node has completed, a lift point straight above the agent takes the
place of that node's retreat (the node is no longer in the path).

The agent stops at these points, so the segments between them and the gripper waypoint are
straight vertical lines (a cubic Hermite segment with both ends at rest is straight). A
point the agent has already passed is left out: an agent inside the column
``|q_xy - W_xy| < r`` between ``W_z - b`` and ``W_z + h`` is descending (or rising) and
goes straight on (``b`` = :data:`BELOW`).
"""

from __future__ import annotations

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
EPS = 1e-3
"""Tolerance of the column's top and of a repeated approach point [m]."""
BELOW = 0.02
"""The column reaches this far below its waypoint [m]: a gripper that overshoots its
waypoint on the way down (an arm sagging under a load, a target on the boundary of a
``distance`` bound) is still descending in the column, not a gripper to bring back up
to the approach point."""


def in_column(q: np.ndarray, w: np.ndarray, h: float, radius: float = COLUMN_RADIUS) -> bool:
    """Whether ``q`` lies in the column of ``radius`` above waypoint ``w``.

    The column spans from :data:`BELOW` under ``w`` to ``h`` above it.
    """
    horizontal = float(np.linalg.norm(q[:2] - w[:2]))
    return horizontal < radius and w[2] - BELOW <= q[2] <= w[2] + h + EPS


def lift_point(q: np.ndarray, last_gripper: np.ndarray | None, h: float) -> np.ndarray | None:
    """Straight above ``q`` at ``h`` over the last gripper waypoint, or ``None``.

    An agent below ``h`` above its last completed gripper node, within :data:`LIFT_RADIUS`
    of it horizontally, first rises straight up from where it is (see the module
    docstring); otherwise there is no lift.
    """
    if last_gripper is None:
        return None
    low = q[2] < last_gripper[2] + h - EPS
    if not (low and in_column(q, last_gripper, h, LIFT_RADIUS)):
        return None
    return np.array([q[0], q[1], last_gripper[2] + h, q[3]])

"""Clearance geometry: where a gripper waits or parks so it keeps away from other grippers.

Both points lie on a ray ``p(s) = o + s u`` (``|u| = 1``, ``s >= 0`` [m]) and keep a
distance of at least ``c`` [m] from a set of obstacle points ``b_i`` (other agents'
waypoints). The ray is inside the ball ``|p - b_i| < c`` on the open interval
``(s_i^-, s_i^+)`` with

``s_i^{+-} = u . (b_i - o) +- sqrt((u . (b_i - o))^2 - |b_i - o|^2 + c^2)``

(no interval when the root is imaginary, i.e. the ray's line misses the ball).
"""

from __future__ import annotations

import numpy as np

__all__ = ["ball_intervals", "first_clear", "last_clear"]

POSITION_DIM = 3
"""Leading entries of a configuration that are a position [m]."""


def ball_intervals(
    origin: np.ndarray, direction: np.ndarray, centres: np.ndarray, radius: float
) -> np.ndarray:
    """Parameter intervals ``(s^-, s^+)`` [m] where the ray is inside each ball.

    Args:
        origin: ``(3,)`` ``o`` [m].
        direction: ``(3,)`` unit ``u``.
        centres: ``(n, 3)`` ball centres ``b_i`` [m].
        radius: ``c`` [m], ``>= 0``.

    Returns:
        ``(k, 2)`` intervals of the balls the ray's line meets (``k <= n``); an interval may
        start or end at negative ``s`` (behind the origin).
    """
    rel = np.asarray(centres, float).reshape(-1, POSITION_DIM) - np.asarray(origin, float)
    along = rel @ np.asarray(direction, float)
    disc = along**2 - np.sum(rel * rel, axis=1) + radius**2
    hit = disc > 0.0
    root = np.sqrt(disc[hit])
    return np.stack([along[hit] - root, along[hit] + root], axis=1).reshape(-1, 2)


def first_clear(
    origin: np.ndarray, target: np.ndarray, centres: np.ndarray, radius: float
) -> np.ndarray:
    """The first point from ``origin`` towards ``target`` at least ``radius`` from all centres.

    Walking ``p(s)`` from ``s = 0``, every ball the walk is inside pushes ``s`` to that
    ball's exit ``s^+``, until ``p(s)`` is outside all of them (a park point: the shortest
    retreat along the segment). Capped at ``target``.

    Args:
        origin: ``(3,)`` start [m].
        target: ``(3,)`` end of the segment [m].
        centres: ``(n, 3)`` obstacle points [m].
        radius: Clearance ``c`` [m].

    Returns:
        ``(3,)`` the point [m]; ``origin`` itself when it is already clear.
    """
    origin = np.asarray(origin, float)
    offset = np.asarray(target, float) - origin
    length = float(np.linalg.norm(offset))
    if length == 0.0:
        return origin.copy()
    u = offset / length
    s = 0.0
    intervals = ball_intervals(origin, u, centres, radius)
    moved = True
    while moved:
        inside = (intervals[:, 0] < s) & (s < intervals[:, 1])
        moved = bool(inside.any())
        if moved:
            s = float(intervals[inside, 1].max())
    return origin + min(s, length) * u


def last_clear(
    node: np.ndarray, start: np.ndarray, centres: np.ndarray, radius: float
) -> np.ndarray:
    """The last point of the segment ``start -> node`` outside every ball (a wait point).

    On the ray from ``node`` back towards ``start``, the point beyond every interval
    ``(s_i^-, s_i^+)`` that meets the segment: ``s_w = max_i s_i^+`` over the balls with
    ``s_i^+ > 0``, capped at ``start`` (an agent already inside waits where it is).

    Args:
        node: ``(3,)`` the waypoint the agent is headed for [m].
        start: ``(3,)`` the agent's current position [m].
        centres: ``(n, 3)`` obstacle points [m].
        radius: Clearance ``c`` [m].

    Returns:
        ``(3,)`` the point [m]; ``node`` itself when no ball meets the segment.
    """
    node = np.asarray(node, float)
    offset = np.asarray(start, float) - node
    length = float(np.linalg.norm(offset))
    if length == 0.0:
        return node.copy()
    u = offset / length
    intervals = ball_intervals(node, u, centres, radius)
    ahead = intervals[intervals[:, 1] > 0.0]
    s = float(ahead[:, 1].max()) if len(ahead) else 0.0
    return node + min(s, length) * u

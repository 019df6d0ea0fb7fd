"""One agent's row of the cycle's plan: the points its spline passes, where it stops, and why.

An agent's row starts at its configuration ``q_j`` and runs through the waypoints of its
remaining nodes (from :mod:`goc_framework.planning.traversal`), with extra points a
physical team needs:

- a **wait point** (:data:`WAIT`) before a node that waits for another agent's node (an
  ``E<=`` row into its first node): the last point of its straight approach that keeps the
  clearance ``c`` from the other agents' waypoints;
- a **park point** (:data:`PARK`) for an agent without remaining nodes that is too close to
  another agent's waypoints, or the **home** point (:data:`HOME`) with ``return_home``;
- vertical approach and retreat points around grasp and release waypoints
  (:func:`with_approach`).

Everything here is a pure function of its arguments; which point an agent that is already
inside the clearance keeps waiting at is the cycle's state (:mod:`goc_framework.mpc.cycle`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from goc_framework.planning.approach import ABOVE, EPS, LIFT, in_column, lift_point
from goc_framework.planning.problems.clearance import first_clear, last_clear
from goc_framework.planning.problems.timing import rest_to_rest_duration

HOME = "<home>"
"""Path key of the final return-home waypoint."""
WAIT = "<wait>"
"""Path key of the wait point before a node that waits for another agent."""
PARK = "<park>"
"""Path key of the park point of an agent without remaining nodes."""
MIN_SEGMENT = 1e-3
"""A wait or park point closer than this to where it would be is left out [m]."""
STILL = (0.01, 0.05)
"""A waypoint within this distance [m] and tilt [rad] of the point before it is a stop: the
agent holds still there (while another acts), and a spline passing it with a velocity would
swing out and back instead."""


@dataclass(frozen=True)
class AgentRow:
    """The points one agent's spline passes in this cycle.

    Attributes:
        keys: Per spline point after ``q_j``, its key: a node id, :data:`WAIT`,
            :data:`PARK`, :data:`HOME`, or an approach point's key
            (:data:`~goc_framework.planning.approach.ABOVE`, ``LIFT``).
        points: ``(N + 1, 4)`` spline points ``(x, y, z, theta)``, row 0 = ``q_j`` [m, rad].
        stops: ``(N,)`` whether the agent is at rest at each point after ``q_j`` (a bool
            array once :func:`agent_row` assembled the row).
        index: For every row the row was built from (row 0 = ``q_j``), its row in ``points``.
        first_node: The input row of the first node of the agent's path.
        n_nodes: How many nodes of the agent's path the row passes.
    """

    keys: list[str]
    points: np.ndarray
    stops: Sequence[bool]
    index: list[int]
    first_node: int = 1
    n_nodes: int = -1

    @property
    def knots(self) -> list[int]:
        """Per node of the agent's path, in order, its spline knot (0: the first point after q_j).

        With them the ``E<=`` / ``E=`` rows of the traversal keep their meaning.
        """
        n = len(self.index) - self.first_node if self.n_nodes < 0 else self.n_nodes
        return [self.index[self.first_node + i] - 1 for i in range(n)]


@dataclass(frozen=True)
class WaitPoint:
    """Where an agent waits before its first node.

    Attributes:
        point: ``(x, y, z, theta)`` [m, rad].
        inside: The agent is already inside the clearance of a blocker, so the point is where
            it is; the cycle then holds it where it *began* to wait instead.
    """

    point: np.ndarray
    inside: bool


def still(before: np.ndarray, after: np.ndarray) -> bool:
    """Whether ``after`` is within :data:`STILL` of ``before`` (position and tilt)."""
    d = np.asarray(after, float) - np.asarray(before, float)
    return bool(np.linalg.norm(d[:3]) < STILL[0] and abs(d[3]) < STILL[1])


def wait_point(
    qj: np.ndarray, node: np.ndarray, blockers: Sequence[np.ndarray], clearance: float
) -> WaitPoint | None:
    """Where agent ``j`` at ``q_j`` waits before its first waypoint ``W``, or ``None``.

    With ``b_i`` the ``blockers`` (waypoints of the ``E<=`` rows into ``W``), the wait point
    is the last point of the segment ``q_j -> W`` outside every ball ``|p - b_i| < c``
    (:func:`~goc_framework.planning.problems.clearance.last_clear`), with the tilt
    interpolated along the segment: on the straight approach, so waiting costs no path
    length. ``None`` when there is no blocker or the point is within :data:`MIN_SEGMENT` of
    ``W`` (it waits at the node).

    Args:
        qj: The agent's configuration ``(4,)`` [m, rad].
        node: Its first waypoint ``W`` ``(4,)`` [m, rad].
        blockers: Positions ``b_i`` ``(3,)`` [m].
        clearance: ``c`` [m].
    """
    if not blockers:
        return None
    wait = last_clear(node[:3], qj[:3], np.asarray(blockers), clearance)
    span = float(np.linalg.norm(qj[:3] - node[:3]))
    frac = float(np.linalg.norm(wait - node[:3])) / span if span > 0.0 else 0.0
    if frac * span <= MIN_SEGMENT:
        return None
    point = np.array([*wait, node[3] + frac * (qj[3] - node[3])])
    return WaitPoint(point, inside=frac >= 1.0)


def park_point(
    qj: np.ndarray, home: np.ndarray, others: Sequence[np.ndarray], clearance: float
) -> np.ndarray | None:
    """Where an agent without remaining nodes goes, or ``None`` (it stays put).

    The first point of the segment from ``q_j`` to its start that is at least ``c`` from
    every remaining waypoint of the other agents
    (:func:`~goc_framework.planning.problems.clearance.first_clear`): the shortest retreat
    along that segment, none when ``q_j`` is already clear.

    Args:
        qj: The agent's configuration ``(4,)`` [m, rad].
        home: Its start ``(4,)`` [m, rad].
        others: The other agents' remaining waypoints, each ``(N_k, 3)`` or wider [m].
        clearance: ``c`` [m].
    """
    if not others:
        return None
    park = first_clear(qj[:3], home[:3], np.vstack([o[:, :3] for o in others]), clearance)
    if float(np.linalg.norm(park - qj[:3])) <= MIN_SEGMENT:
        return None
    return np.array([*park, qj[3]])


def agent_row(
    qj: np.ndarray,
    path: Sequence[str],
    waypoints: np.ndarray,
    at_rest: Sequence[bool],
    gripper_keys: frozenset[str],
    wait: np.ndarray | None,
    tail: tuple[str, np.ndarray] | None,
    approach_height: float,
    last_grip: np.ndarray | None,
) -> AgentRow:
    """Assemble one agent's row from its path and the extra points.

    Args:
        qj: The agent's configuration ``(4,)`` [m, rad].
        path: Its remaining nodes, in order.
        waypoints: Their waypoints ``(len(path), 4)`` [m, rad].
        at_rest: Per node, whether it is passed at rest (acts with a gripper or a meeting).
        gripper_keys: The nodes that act with a gripper (approached vertically).
        wait: The wait point before the first node, if any.
        tail: ``(key, point)`` after the last node (:data:`HOME` or :data:`PARK`), if any.
        approach_height: ``h`` of the vertical approach (0: none) [m].
        last_grip: Where the agent last acted with its gripper, if anywhere [m, rad].
    """
    rows = [qj, *waypoints]
    stop = [at_rest[i] or still(rows[i], rows[i + 1]) for i in range(len(path))]
    key = list(path)
    if wait is not None:
        rows.insert(1, wait)
        stop.insert(0, True)
        key.insert(0, WAIT)
    if tail is not None:
        rows.append(tail[1])
        stop.append(True)
        key.append(tail[0])
    grip = [k in gripper_keys for k in key]
    row = with_approach(
        key, np.asarray(rows, float).reshape(-1, 4), stop, grip, approach_height, last_grip
    )
    return dataclasses.replace(
        row,
        stops=np.asarray(row.stops, bool),
        first_node=1 + int(wait is not None),
        n_nodes=len(path),
    )


def turn_split(
    qd: np.ndarray, points: Sequence[np.ndarray], turning: set[int]
) -> dict[int, tuple[np.ndarray, float]]:
    """Per turning agent ``j``: its velocity along its new direction, and the rest's size.

    With ``v`` its velocity and ``u`` the unit direction from row 0 to row 1 of
    ``points[j]``: ``(a, |v - a|)`` with ``a = max(v . u, 0) u`` [m/s].
    """
    qd = np.asarray(qd, float)
    out = {}
    for j in sorted(turning):
        ahead = points[j][1, :3] - points[j][0, :3] if len(points[j]) > 1 else np.zeros(3)
        norm = float(np.linalg.norm(ahead))
        u = ahead / norm if norm > MIN_SEGMENT else np.zeros(3)
        along = max(float(qd[j, :3] @ u), 0.0) * u
        out[j] = (along, float(np.linalg.norm(qd[j, :3] - along)))
    return out


def warm_taus(
    t: float,
    rows: Sequence[AgentRow],
    arrivals: Mapping[tuple[int, str], float],
    accel_weight: float,
    tau_min: float,
    tau_max: float,
) -> tuple[np.ndarray, ...]:
    """Warm start of the timing problem: previous arrival times as time deltas from ``t``.

    A segment into a point without a previous arrival (or one already passed) gets the
    rest-to-rest optimum ``(36 w L^2)^(1/4)`` of its length ``L`` [s]; every delta is clipped
    to ``[tau_min, tau_max]``.

    Args:
        t: Now [s].
        rows: The agents' rows.
        arrivals: ``(agent, key)`` -> arrival time planned in the previous cycle [s].
        accel_weight: ``w``.
        tau_min: Shortest segment [s].
        tau_max: Longest segment [s].
    """
    out = []
    for j, row in enumerate(rows):
        lengths = np.linalg.norm(np.diff(row.points[:, :3], axis=0), axis=1)
        rest = rest_to_rest_duration(lengths**2, accel_weight)
        taus, prev = [], 0.0
        for i, k in enumerate(row.keys):
            arrival = arrivals.get((j, k))
            if arrival is not None and arrival - t > prev:
                taus.append(arrival - t - prev)
            else:
                taus.append(rest[i])
            prev += taus[-1]
        out.append(np.clip(np.asarray(taus, float), tau_min, tau_max))
    return tuple(out)


def with_approach(
    keys: list[str],
    points: np.ndarray,
    stops: list[bool],
    gripper: list[bool],
    height: float,
    last_gripper: np.ndarray | None = None,
) -> AgentRow:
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
        The new row; its ``index`` maps every input row to its row in ``points``.
    """
    pts = np.asarray(points, float)
    if height <= 0.0:
        return AgentRow(list(keys), pts.copy(), list(stops), list(range(len(pts))))
    up = np.array([0.0, 0.0, height, 0.0])
    q = pts[0]
    out_keys: list[str] = []
    out_pts: list[np.ndarray] = [q]
    out_stops: list[bool] = []
    index = [0]

    def add(key: str, point: np.ndarray, stop: bool) -> None:
        if key == ABOVE and np.linalg.norm(out_pts[-1][:3] - point[:3]) < EPS:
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
    return AgentRow(out_keys, np.asarray(out_pts), out_stops, index)

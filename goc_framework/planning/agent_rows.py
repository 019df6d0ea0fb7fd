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

Everything here is a pure function of its arguments. :func:`plan_rows` assembles every
agent's row of one cycle from the pieces of the episode's state it reads (where waiting
agents hold, which agents turn, where each last used its gripper) and returns the rows with
the new waits and turns; the cycle applies them (:mod:`goc_framework.mpc.episode_state`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from goc_framework.planning.approach import ABOVE, EPS, LIFT, in_column, lift_point
from goc_framework.planning.assignment.candidates import Candidate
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
    stops: Sequence[bool] | np.ndarray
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


Waiting = Mapping[int, tuple[str, np.ndarray]]
"""Agent -> (the node it waits for, the point where it holds while it waits [m, rad])."""


@dataclass(frozen=True)
class RowSettings:
    """What the rows of every cycle of one episode are built with.

    Attributes:
        gripper_nodes: The nodes that act with a gripper (passed at rest, approached
            vertically).
        approach_height: ``h`` of the vertical approach (0: none) [m].
        clearance: ``c``, the distance wait and park points keep from other agents'
            waypoints [m].
        return_home: After its last node an agent returns to its start (else it parks).
        turn_speed: A turn ends once the velocity across the new direction is at most this
            [m/s].
        bases: Per agent, its base ``(2,)`` or wider [m], or ``None`` when the task gives none.
        home: ``(M, 4)`` the agents' configurations at the episode's start [m, rad].
    """

    gripper_nodes: frozenset[str]
    approach_height: float
    clearance: float
    return_home: bool
    turn_speed: float
    bases: tuple[np.ndarray | None, ...]
    home: np.ndarray


@dataclass(frozen=True)
class RowPlan:
    """The rows of one cycle and what the cycle's state becomes with them.

    Attributes:
        rows: Per agent, its :class:`AgentRow`.
        waiting: The new :data:`Waiting`: agents inside a blocker's clearance and where they
            hold.
        turning: The agents still turning (their turn not yet ended).
        v0: Per agent, the initial velocity of its spline [m/s, rad/s].
    """

    rows: list[AgentRow]
    waiting: dict[int, tuple[str, np.ndarray]]
    turning: set[int]
    v0: tuple[np.ndarray, ...]


def passed_at_rest(v: str, actors: Mapping[str, tuple[int, ...]], gripper: frozenset[str]) -> bool:
    """Whether node ``v`` is a stop: it acts with the gripper or several agents meet there."""
    return v in gripper or len(actors[v]) > 1


def still_lifting(
    q: np.ndarray, last_gripper: Mapping[int, np.ndarray], height: float
) -> dict[int, np.ndarray]:
    """The agents whose lift after their last gripper node is not over yet.

    The lift after a gripper node (:func:`~goc_framework.planning.approach.lift_point`) is
    one rise; an agent that has risen from it or moved away forgets it, so coming down near
    that node again (a cube placed within a few centimetres of where it was picked up) it
    goes on to its next point instead of rising once more.

    Args:
        q: ``(M, 4)`` the agents' configurations [m, rad].
        last_gripper: Agent -> where it last acted with its gripper [m, rad].
        height: ``h`` of the vertical approach [m].
    """
    return {
        j: p
        for j, p in last_gripper.items()
        if lift_point(np.asarray(q[j], float), p, height) is not None
    }


def wait_points(
    q: np.ndarray,
    wps: Sequence[np.ndarray],
    le: Sequence[tuple[int, int, int, int]],
    clearance: float,
) -> list[WaitPoint | None]:
    """Per agent, :func:`wait_point` before its first node.

    Args:
        q: ``(M, 4)`` the agents' configurations [m, rad].
        wps: Per agent, its waypoints ``(N_j, 4)`` in path order [m, rad].
        le: The ``E<=`` rows ``(j_a, l_a, j_b, l_b)``; the blockers of agent ``j`` are the
            waypoints of the rows into its first node (``j_b = j``, ``l_b = 0``).
        clearance: ``c`` [m].
    """
    out: list[WaitPoint | None] = []
    for j in range(len(wps)):
        blockers = [wps[ja][la][:3] for ja, la, jb, lb in le if jb == j and lb == 0]
        out.append(wait_point(q[j], wps[j][0], blockers, clearance) if blockers else None)
    return out


def retreat(j: int, point: np.ndarray, wps: Sequence[np.ndarray], s: RowSettings) -> np.ndarray:
    """Where agent ``j``, inside a blocker's clearance at ``point``, holds while it waits.

    Where it is, in a world of points (``approach_height`` 0). In a world of bodies an arm
    waiting there stands in the way of the one it waits for (it holds a cube low beside the
    goal the other must place on), so it backs off to the first point clear of the other
    agents' remaining waypoints (:func:`park_point`) on the way from ``point`` towards
    ``r = point + c u``: ``u`` the horizontal direction from the nearest of those waypoints
    to the agent's base (to its start when the task gives no base), ``c`` the clearance
    [m]; where it is when that way is never clear.
    """
    if s.approach_height <= 0.0:
        return point
    others = [w for k, w in enumerate(wps) if k != j and len(w)]
    if not others:
        return point
    pts = np.vstack([o[:, :3] for o in others])
    nearest = pts[np.argmin(np.linalg.norm(pts - point[:3], axis=1))]
    base = s.bases[j]
    toward = s.home[j][:2] if base is None else np.asarray(base, float)[:2]
    u = np.zeros(4)
    u[:2] = toward - nearest[:2]
    norm = float(np.linalg.norm(u))
    if norm < 1e-9:
        return point
    back = park_point(point, point + s.clearance * u / norm, others, s.clearance)
    return point if back is None else back


def held_waits(
    waits: Sequence[WaitPoint | None],
    paths: Sequence[Sequence[str]],
    waiting: Waiting,
    wps: Sequence[np.ndarray],
    s: RowSettings,
) -> dict[int, tuple[str, np.ndarray]]:
    """The new :data:`Waiting`: where each agent inside a blocker's clearance holds.

    An agent already inside the clearance waits where it was when it began to wait for its
    first node (:func:`retreat` from there), not wherever it is now, and the horizon holds
    it exactly there: a wait point that moved with the agent, or a slow spline back to it,
    would not hold it against a world's drift (an arm sagging under its load would sink
    on). Agents that wait outside the clearance, or not at all, are dropped.
    """
    out = dict(waiting)
    for j, (wait, path) in enumerate(zip(waits, paths, strict=True)):
        if wait is None or not wait.inside:
            out.pop(j, None)
            continue
        node_id = path[0] if path else ""
        held = out.get(j)
        if held is None or held[0] != node_id:
            out[j] = (node_id, retreat(j, wait.point, wps, s))
    return out


def wait_at(j: int, wait: WaitPoint | None, waiting: Waiting) -> np.ndarray | None:
    """The point agent ``j`` waits at this cycle: its held point when inside the clearance."""
    if wait is None:
        return None
    if wait.inside and j in waiting:
        return waiting[j][1].copy()
    return wait.point


def tail(
    j: int, qj: np.ndarray, wps: Sequence[np.ndarray], s: RowSettings
) -> tuple[str, np.ndarray] | None:
    """The point after agent ``j``'s last node: ``(HOME, start)``, ``(PARK, p)`` or none."""
    if s.return_home:
        return HOME, s.home[j]
    if len(wps[j]):
        return None
    others = [w for k, w in enumerate(wps) if k != j and len(w)]
    park = park_point(qj, s.home[j], others, s.clearance)
    return None if park is None else (PARK, park)


def end_turns(
    qd: np.ndarray, points: Sequence[np.ndarray], turning: set[int], turn_speed: float
) -> set[int]:
    """The agents still turning.

    A turn ends once the velocity across the agent's new direction (:func:`turn_split`) is
    at most ``turn_speed`` [m/s].
    """
    ended = {
        j for j, (_, across) in turn_split(qd, points, turning).items() if across <= turn_speed
    }
    return turning - ended


def spline_v0(
    qd: np.ndarray, points: Sequence[np.ndarray], turning: set[int]
) -> tuple[np.ndarray, ...]:
    """Per agent, the initial velocity of its spline [m/s, rad/s].

    The observed velocity ``v``, except for an agent turning: after a backtrack, or after a
    node passed at rest progressed shortly before the agent stopped there, its motion was
    meant for a point that is no longer next. Its spline then starts with only
    ``max(v . u, 0) u``, the part along the direction ``u`` to its next point, so the new
    path is straight and the horizon brakes the rest instead of the spline bending around
    it. The turn ends (:func:`end_turns`) once the rest is at most ``turn_speed``.
    """
    qd = np.asarray(qd, float)
    out = [qd[j].copy() for j in range(len(qd))]
    for j, (along, _) in turn_split(qd, points, turning).items():
        out[j][:3] = along
    return tuple(out)


def plan_rows(
    q: np.ndarray,
    qd: np.ndarray,
    cand: Candidate,
    waiting: Waiting,
    turning: set[int],
    last_gripper: Mapping[int, np.ndarray],
    s: RowSettings,
) -> RowPlan:
    """Per agent, its row of spline points, and the waits and turns that come with them.

    A node passed at rest (:func:`passed_at_rest`) or within :data:`STILL` of where the
    agent already is is a stop. An agent whose next node waits for another agent's node (an
    ``E<=`` row into it) first goes to a wait point on its straight approach
    (:func:`wait_points`) and holds there (where it began to wait, :func:`held_waits`, when
    it is already inside the clearance). After its last node an agent returns home
    (``return_home``) or parks (:func:`tail`). With ``approach_height > 0`` grasp and release
    waypoints are approached and left vertically.

    Args:
        q: ``(M, 4)`` the agents' configurations [m, rad].
        qd: ``(M, 4)`` their velocities [m/s, rad/s].
        cand: The candidate whose waypoints the rows pass (solved).
        waiting: The :data:`Waiting` of the previous cycle.
        turning: The agents turning after a backtrack or a stop.
        last_gripper: Agent -> where it last acted with its gripper [m, rad].
        s: The episode's row settings.
    """
    assert cand.solution is not None
    wps = cand.problem.waypoints(cand.solution.w)
    q = np.asarray(q, float)
    waits = wait_points(q, wps, cand.paths.le, s.clearance)
    held = held_waits(waits, cand.paths.paths, waiting, wps, s)
    rows = [
        agent_row(
            q[j],
            path,
            wps[j],
            [passed_at_rest(v, cand.actors, s.gripper_nodes) for v in path],
            s.gripper_nodes,
            wait_at(j, waits[j], held),
            tail(j, q[j], wps, s),
            s.approach_height,
            last_gripper.get(j),
        )
        for j, path in enumerate(cand.paths.paths)
    ]
    points = [row.points for row in rows]
    still_turning = end_turns(qd, points, turning, s.turn_speed)
    return RowPlan(rows, held, still_turning, spline_v0(qd, points, still_turning))

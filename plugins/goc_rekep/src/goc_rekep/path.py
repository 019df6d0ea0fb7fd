"""ReKep's path problem and the trajectory that follows its solution.

Path problem: ``N`` intermediate control points ``X_a(1..N)`` per acting agent ``a`` from its
current configuration to its subgoal, ``P_a = [q0_a, X_a(1), ..., X_a(N), g_a]``::

    min_x  sum_a sum_i cbar(P_a(i), P_a(i+1))
             + w_s sum_a sum_i |S (P_a(i+1) - 2 P_a(i) + P_a(i-1))|^2
    s.t.   every path constraint of the stage at every control point,
           every acting agent's reach sphere at every control point,
           z >= z_min, |theta| <= pi,

with ``cbar(a, b) = sqrt(|S (b - a)|^2 + delta^2) - delta`` and ``S = diag(1, 1, 1, s_theta)``
(path length plus smoothness; ``cbar`` and the constraint instances are those of
:mod:`goc_framework.planning.problems.nlp`, shared with GoC-MPC's waypoint problem). The
decision vector ``x`` stacks ``X_a(i)`` agent by agent, point by point. As in ReKep,
keypoints held by an acting agent move rigidly with its gripper (``p_k = X_h(i)[:3] + r_k``),
so a ``hold`` path constraint holds on the whole path by construction (it is evaluated all
the same); other keypoints stay where they were observed.
A path constraint none of whose operands the path moves (e.g. another agent's ``hold``
while that agent holds still) is left out: no path changes it (backtracking checks it).

Trajectory: the polyline ``P_a`` is followed at a trapezoidal speed profile (start at the
current speed along the path, cruise at ``speed``, stop at the subgoal, accelerations of at
most ``accel``) in the metric ``diag(1, 1, 1, v_x / v_theta)``, which keeps every axis within
its velocity limit. The command never runs ahead of the arm along the path: its arc length
is at most ``s_q + k speed dt`` at the ``k``-th sample, where ``s_q`` is the arm's own progress
(its projection onto the polyline, searched forward from the last one). ReKep sends the arm
through its path's points in turn; a schedule by the clock alone ran on while a physical
arm lagged, and the command, clipped from where the arm was, cut the corner at the approach
point and swept the open fingers into the cube they were reaching for.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from goc_framework.model.constraints import AGENT_DIM, POINT_DIM, Reach
from goc_framework.model.graph import TaskGraph
from goc_framework.planning.problems.nlp import (
    OperandMap,
    Term,
    cbar,
    cbar_gradient,
    stack_jacobian,
    stack_values,
)
from goc_rekep.stages import Stage

D = AGENT_DIM
MARGIN = np.array([0.15, 0.15, 0.15, 0.5])
"""Margin of the global search box around the start and the subgoal ([m], [m], [m], [rad])."""


@dataclass
class PathProblem:
    """The built path problem of one stage (see the module docstring).

    Attributes:
        agents: The acting agents.
        q0: ``(A, 4)`` their current configurations.
        goal: ``(A, 4)`` their subgoals.
        n_points: ``N``, control points per agent.
        terms: The constraint instances (operands read from ``x`` or constant).
        lower: ``(n,)`` lower bounds of ``x``.
        upper: ``(n,)`` upper bounds of ``x``.
        scale: ``(4,)`` the metric ``S``.
        delta: Smoothing of ``cbar`` [m].
        smooth: ``w_s``, weight of the smoothness term [1/m].
    """

    agents: tuple[int, ...]
    q0: np.ndarray
    goal: np.ndarray
    n_points: int
    terms: list[Term]
    lower: np.ndarray
    upper: np.ndarray
    scale: np.ndarray
    delta: float = 1e-3
    smooth: float = 1.0

    @property
    def n(self) -> int:
        """Number of decision variables."""
        return len(self.agents) * self.n_points * D

    def start(self, a: int, i: int) -> int:
        """Where ``X_a(i)`` (``i = 1..N``) starts in ``x``."""
        return D * (a * self.n_points + i - 1)

    def points(self, x: np.ndarray) -> np.ndarray:
        """``(A, N + 2, 4)``: every agent's ``P_a``."""
        inner = np.asarray(x, float).reshape(len(self.agents), self.n_points, D)
        return np.concatenate([self.q0[:, None], inner, self.goal[:, None]], axis=1)

    def objective(self, x: np.ndarray) -> float:
        """``f(x)`` [m]."""
        p = self.points(x)
        length = cbar(np.diff(p, axis=1), self.scale, self.delta)
        s = (p[:, 2:] - 2.0 * p[:, 1:-1] + p[:, :-2]) * self.scale
        return float(length.sum() + self.smooth * (s * s).sum())

    def gradient(self, x: np.ndarray) -> np.ndarray:
        """``df/dx``."""
        p = self.points(x)
        u = cbar_gradient(np.diff(p, axis=1), self.scale, self.delta)  # (A, N + 1, 4)
        g = np.zeros_like(p)
        g[:, 1:] += u
        g[:, :-1] -= u
        s = 2.0 * self.smooth * (p[:, 2:] - 2.0 * p[:, 1:-1] + p[:, :-2]) * self.scale**2
        g[:, 2:] += s
        g[:, 1:-1] -= 2.0 * s
        g[:, :-2] += s
        return g[:, 1:-1].reshape(-1)

    def constraints(self, x: np.ndarray) -> np.ndarray:
        """``g(x)``; ``<= 0`` is feasible."""
        return stack_values(self.terms, x)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """``dg/dx``, shape ``(m, n)``."""
        return stack_jacobian(self.terms, x, self.n)


def build_path_problem(
    task: TaskGraph,
    stage: Stage,
    assign: Sequence[int],
    q: np.ndarray,
    goal: np.ndarray,
    keypoints: Mapping[str, np.ndarray],
    offsets: Mapping[str, np.ndarray],
    held: Mapping[str, int],
    n_points: int,
    scale: np.ndarray,
    smooth: float,
    z_min: float,
) -> PathProblem:
    """Build the path problem of ``stage`` (pure: no solver).

    Args:
        task: The task graph.
        stage: The current stage.
        assign: The static assignment.
        q: ``(M, 4)`` current configurations of every agent.
        goal: ``(A, 4)`` the acting agents' subgoals.
        keypoints: Observed keypoint positions [m].
        offsets: Grasp offsets ``r_k`` of the keypoints held now [m].
        held: Held keypoint -> its holder.
        n_points: ``N``.
        scale: The metric ``S``.
        smooth: ``w_s``.
        z_min: Lowest gripper height [m].

    Returns:
        The problem.
    """
    acting = {j: a for a, j in enumerate(stage.agents)}
    q = np.asarray(q, float)
    prob = PathProblem(
        agents=stage.agents,
        q0=q[list(stage.agents)].copy(),
        goal=np.asarray(goal, float).reshape(len(stage.agents), D).copy(),
        n_points=int(n_points),
        terms=[],
        lower=np.tile([-np.inf, -np.inf, z_min, -np.pi], len(stage.agents) * n_points),
        upper=np.tile([np.inf, np.inf, np.inf, np.pi], len(stage.agents) * n_points),
        scale=np.asarray(scale, float),
        smooth=float(smooth),
    )

    def agent_map(j: int, i: int) -> OperandMap:
        if j in acting:
            return OperandMap(prob.start(acting[j], i), D, np.zeros(D))
        return OperandMap(-1, D, q[j].copy())

    def keypoint_map(k: str, i: int) -> OperandMap:
        h = held.get(k)
        if h is not None and h in acting and k in offsets:
            return OperandMap(prob.start(acting[h], i), POINT_DIM, np.asarray(offsets[k], float))
        return OperandMap(-1, POINT_DIM, np.asarray(keypoints[k], float).copy())

    for i in range(1, n_points + 1):
        for e in stage.path_edges:
            edge_actors = task.actors_of(task.nodes[e.source], assign)
            for c in e.constraints:
                maps = []
                for op in c.operands:
                    if op.kind == "agent":
                        maps.append(agent_map(edge_actors[int(op.ref)], i))
                    elif op.kind == "keypoint":
                        maps.append(keypoint_map(op.ref, i))
                    else:
                        value = offsets.get(op.ref.split(":", 1)[-1], np.zeros(op.dim))
                        maps.append(OperandMap(-1, op.dim, np.asarray(value, float)))
                if any(mp.start >= 0 for mp in maps):  # constant rows: no path changes them
                    prob.terms.append(Term(c, tuple(maps), f"{e.source}->{e.target}@{i}"))
        for j in acting:
            agent = task.agents[j]
            if agent.base is not None and agent.reach is not None:
                c = Reach(base=agent.base, reach=agent.reach)
                prob.terms.append(Term(c, (agent_map(j, i),), f"reach:{agent.name}@{i}"))
    return prob


def search_box(prob: PathProblem) -> tuple[np.ndarray, np.ndarray]:
    """The finite box of the global search: start and subgoal grown by :data:`MARGIN`."""
    lo = np.minimum(prob.q0, prob.goal) - MARGIN  # (A, 4)
    hi = np.maximum(prob.q0, prob.goal) + MARGIN
    lo_x = np.repeat(lo, prob.n_points, axis=0).reshape(-1)
    hi_x = np.repeat(hi, prob.n_points, axis=0).reshape(-1)
    return np.maximum(lo_x, prob.lower), np.minimum(hi_x, prob.upper)


def resample(polyline: np.ndarray, n: int, metric: np.ndarray) -> np.ndarray:
    """``(n, 4)`` points evenly spaced (by arc length) strictly inside ``polyline``."""
    seg = np.linalg.norm(np.diff(polyline, axis=0) * metric, axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 1e-12:
        return np.repeat(polyline[:1], n, axis=0)
    targets = s[-1] * np.arange(1, n + 1) / (n + 1)
    return np.stack([np.interp(targets, s, polyline[:, d]) for d in range(D)], axis=1)


def remaining_polyline(previous: np.ndarray, q0: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The part of ``previous`` ahead of ``q0``, from ``q0`` to the (new) ``goal``."""
    if len(previous) < 2:
        return np.vstack([q0[None], goal[None]])
    a, b = previous[:-1], previous[1:]
    ab = b - a
    den = np.maximum((ab * ab).sum(axis=1), 1e-12)
    lam = np.clip(((q0 - a) * ab).sum(axis=1) / den, 0.0, 1.0)
    dist = np.linalg.norm(a + lam[:, None] * ab - q0, axis=1)
    k = int(np.argmin(dist))
    return np.vstack([q0[None], previous[k + 1 : -1], goal[None]])


def initial_point(
    prob: PathProblem, previous: Sequence[np.ndarray] | None, metric: np.ndarray
) -> np.ndarray:
    """Warm start: the previous path ahead of each agent, resampled; else straight lines."""
    out = []
    for a in range(len(prob.agents)):
        if previous is not None:
            line = remaining_polyline(previous[a], prob.q0[a], prob.goal[a])
        else:
            line = np.vstack([prob.q0[a], prob.goal[a]])
        out.append(resample(line, prob.n_points, metric))
    return np.concatenate(out).reshape(-1)


def trapezoid(length: float, v0: float, speed: float, accel: float, t: np.ndarray) -> np.ndarray:
    """Arc length ``s(t)`` of a rest-ending trapezoidal profile over ``length`` [m].

    Starts at speed ``v0`` (clipped to ``[0, speed]``), accelerates at ``accel`` up to
    ``speed`` (or the peak the length allows), cruises, and decelerates at ``accel`` to stop
    at ``length``; when ``v0`` is too high to stop in time, it decelerates harder.
    """
    t = np.asarray(t, float)
    if length <= 0.0:
        return np.zeros_like(t)
    v0 = float(np.clip(v0, 0.0, speed))
    if v0 * v0 / (2.0 * accel) >= length:
        dec = v0 * v0 / (2.0 * length)
        tt = np.minimum(t, v0 / dec)
        return np.minimum(v0 * tt - 0.5 * dec * tt * tt, length)
    vp = min(speed, float(np.sqrt(accel * length + 0.5 * v0 * v0)))
    t1 = (vp - v0) / accel
    s1 = (vp * vp - v0 * v0) / (2.0 * accel)
    s3 = vp * vp / (2.0 * accel)
    t2 = max(length - s1 - s3, 0.0) / vp
    t3 = vp / accel
    out = np.empty_like(t)
    acc = t < t1
    out[acc] = v0 * t[acc] + 0.5 * accel * t[acc] ** 2
    cruise = (t >= t1) & (t < t1 + t2)
    out[cruise] = s1 + vp * (t[cruise] - t1)
    tau = np.clip(t - t1 - t2, 0.0, t3)
    braking = t >= t1 + t2
    out[braking] = s1 + vp * t2 + vp * tau[braking] - 0.5 * accel * tau[braking] ** 2
    return np.minimum(out, length)


@dataclass
class Trajectory:
    """The acting agents' polylines with their speed profiles, from world time ``t0``.

    Attributes:
        t0: World time the trajectory starts [s].
        agents: The acting agents.
        polylines: Per acting agent, ``(K, 4)`` vertices from its start to its subgoal.
        v0: ``(A,)`` start speeds along the paths [m/s].
        speed: Cruise speed [m/s].
        accel: Acceleration [m/s^2].
        metric: ``(4,)`` the arc-length metric.
    """

    t0: float
    agents: tuple[int, ...]
    polylines: list[np.ndarray]
    v0: np.ndarray
    speed: float
    accel: float
    metric: np.ndarray
    _arcs: list[np.ndarray] = field(default_factory=list, repr=False)
    _done: np.ndarray = field(init=False, repr=False)
    _sent: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._done = np.zeros(len(self.polylines))
        self._sent = np.zeros(len(self.polylines), dtype=bool)
        self._arcs = []
        for a, line in enumerate(self.polylines):
            seg = np.linalg.norm(np.diff(line, axis=0) * self.metric, axis=1)
            keep = np.concatenate([[True], seg > 1e-9])
            self.polylines[a] = line[keep]
            self._arcs.append(np.concatenate([[0.0], np.cumsum(seg[seg > 1e-9])]))

    def sample(self, a: int, t: np.ndarray) -> np.ndarray:
        """``(len(t), 4)`` configurations of acting agent ``a`` at world times ``t`` [s].

        The schedule alone; :meth:`follow` caps it at the arm's progress.
        """
        return self._at(a, self._arc(a, t, None))

    def _arc(self, a: int, t: np.ndarray, cap: np.ndarray | None) -> np.ndarray:
        """Arc lengths of agent ``a``'s schedule at times ``t``, at most ``cap`` [m]."""
        s = trapezoid(
            float(self._arcs[a][-1]), float(self.v0[a]), self.speed, self.accel, t - self.t0
        )
        return s if cap is None else np.minimum(s, cap)

    def _at(self, a: int, s: np.ndarray) -> np.ndarray:
        """``(len(s), 4)`` points of agent ``a``'s polyline at arc lengths ``s``."""
        arc, line = self._arcs[a], self.polylines[a]
        if len(arc) < 2:
            return np.repeat(line[:1], len(s), axis=0)
        return np.stack([np.interp(s, arc, line[:, d]) for d in range(D)], axis=1)

    def follow(self, a: int, q: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The command samples of agent ``a`` at ``q`` for the evenly spaced times ``t`` [s].

        The schedule capped at ``s_q + k speed dt`` (see the module docstring); ``s_q`` is
        searched forward from the last call's, at most four cruise steps on. Records whether
        the first sample is the polyline's end (:attr:`sent`).
        """
        t = np.asarray(t, float)
        dt = float(t[1] - t[0]) if len(t) > 1 else float(t[0] - self.t0)
        step = self.speed * max(dt, 0.0)
        low = float(self._done[a])
        self._done[a] = self.progress(a, q, low, low + 4.0 * step)
        s = self._arc(a, t, self._done[a] + step * np.arange(1, len(t) + 1))
        self._sent[a] = bool(len(s) and s[0] >= float(self._arcs[a][-1]) - 1e-9)
        return self._at(a, s)

    @property
    def sent(self) -> bool:
        """Whether the last :meth:`follow` of every agent commanded its polyline's end first.

        ReKep's action queue is empty: every point of the path has been sent and the arm is
        on its final move to the subgoal.
        """
        return bool(self._sent.all())

    def progress(self, a: int, q: np.ndarray, low: float, high: float) -> float:
        """Arc length of the point of agent ``a``'s polyline nearest ``q``, in ``[low, high]``.

        Distances are measured in :attr:`metric`; the search window keeps the progress from
        jumping to a later, nearer-looking part of the path (the descent beside the arm).
        """
        arc = self._arcs[a]
        if len(arc) < 2:
            return 0.0
        high = min(max(high, low), float(arc[-1]))
        grid = np.linspace(low, high, 33)
        points = self._at(a, grid)
        dist = np.linalg.norm((points - np.asarray(q, float)) * self.metric, axis=1)
        return float(grid[int(np.argmin(dist))])


def start_speed(qd: np.ndarray, polyline: np.ndarray, metric: np.ndarray) -> float:
    """The current speed along the first segment of ``polyline`` (0 if moving away) [m/s]."""
    d = (polyline[1] - polyline[0]) * metric if len(polyline) > 1 else np.zeros(D)
    n = float(np.linalg.norm(d))
    return max(0.0, float((np.asarray(qd, float) * metric) @ d) / n) if n > 1e-9 else 0.0

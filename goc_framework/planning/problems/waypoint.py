"""The waypoints subproblem for one assignment (paper Sec. III-C a), as a pure builder.

For a fixed assignment ``A`` (vector ``assign``) and the agent paths it induces, the
decision vector ``w`` stacks one configuration ``W_j(v) = (x, y, z, theta)`` per agent
``j`` and node ``v`` of its path. Keypoints are not decision variables: the rigid-motion
model ``h-bar`` makes each keypoint an affine function of ``w`` at every node:

- ``p_k(v) = W_h(v)[:3] + r_k`` when ``k`` is carried into ``v`` (``v`` is the target of a
  ``hold`` edge on ``k``) by holder ``h``, with ``r_k`` the grasp offset [m];
- else ``p_k(v) = W_h(u)[:3] + r_k`` for the latest remaining ancestor ``u`` of ``v`` into
  which ``k`` was carried (released there, it stays put);
- else ``p_k(v)`` is the observed position (a keypoint nobody moves stays put).

Objective (the paper's geodesic surrogate, summed along each agent's path from its current
configuration ``q0_j``): ``f(w) = sum_j sum_l cbar(P_j[l-1], P_j[l])`` with ``P_j[-1] = q0_j``
and ``cbar(a, b) = sqrt(|S (a - b)|^2 + delta^2) - delta`` [m], ``S = diag(1, 1, 1, s_theta)``
(:mod:`goc_framework.planning.problems.nlp`, shared with the ReKep baseline's path problem).
Constraints ``g(w) <= 0``: every node constraint at its node, every edge constraint at both
ends, the reach sphere of every agent with a base, and the shell of every agent's
:class:`~goc_framework.model.workspace.Workspace` (``r_min <= |p - c| <= r_max``) at every
node of its path. Bounds: ``z >= z_min``, ``|theta| <= pi``, and the workspace's box.
A constraint that reads no entry of ``w`` (every operand an observed keypoint nobody moves,
or a parameter) is left out: no waypoint can change it, and with the planning tolerances it
could only make the problem infeasible. The cycle still checks it on the observations, for
progression at its node and for backtracking on its edge (e.g. a tower that must stay put).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from goc_framework.model.constraints import (
    AGENT_DIM,
    POINT_DIM,
    At,
    Constraint,
    Grasp,
    Reach,
    ReachHole,
)
from goc_framework.model.graph import Edge, TaskGraph
from goc_framework.planning.problems.nlp import (
    OperandMap,
    Term,
    cbar,
    cbar_gradient,
    stack_jacobian,
    stack_values,
)
from goc_framework.planning.traversal import AgentPaths

D = AGENT_DIM


@dataclass
class WaypointSolution:
    """Result of the waypoint subproblem for one assignment.

    Attributes:
        success: Whether a feasible point was found (max violation <= the solver's tolerance).
        w: Decision vector (see :class:`~goc_framework.planning.problems.waypoint.WaypointProblem`).
        objective: Surrogate objective at ``w`` [m].
        violation: Max constraint violation at ``w``.
        iterations: Solver iterations.
        info: Backend-specific extras.
        finished: ``False`` when a deadline stopped the solver before its own stopping
            rule (:meth:`~goc_framework.planning.slots.WaypointSolver.solve_until`); ``w``
            is then its last iterate.
    """

    success: bool
    w: np.ndarray
    objective: float
    violation: float
    iterations: int = 0
    info: dict[str, Any] = field(default_factory=dict)
    finished: bool = True


@dataclass
class WaypointProblem:
    """The built waypoint NLP for one assignment.

    Attributes:
        assign: The assignment (agent index per subtask).
        paths: The agent paths of this assignment.
        q0: ``(M, 4)`` current configurations.
        index: ``(agent, node) -> start`` of ``W_agent(node)`` in ``w``.
        terms: The constraint instances.
        lower: ``(n,)`` lower bounds of ``w``.
        upper: ``(n,)`` upper bounds of ``w``.
        scale: ``(4,)`` the metric ``S`` of the objective.
        delta: Smoothing of ``cbar`` [m].
        w_guess: A heuristic initial point (targets reached exactly where the model allows).
    """

    assign: tuple[int, ...]
    paths: AgentPaths
    q0: np.ndarray
    index: dict[tuple[int, str], int]
    terms: list[Term]
    lower: np.ndarray
    upper: np.ndarray
    scale: np.ndarray
    delta: float
    w_guess: np.ndarray = field(default_factory=lambda: np.zeros(0))
    observed: list[tuple[OperandMap, str]] = field(default_factory=list)

    def refresh(self, q0: np.ndarray, keypoints: Mapping[str, np.ndarray]) -> None:
        """Update the numbers a new observation changes, in place (same structure).

        ``q0`` and the observed keypoint positions are the only data of the problem that
        change while ``R``, the assignment and the grasp offsets stay the same; the
        heuristic point ``w_guess`` keeps the values of the build.
        """
        self.q0[...] = q0
        for mp, k in self.observed:
            mp.c[...] = keypoints[k]

    @property
    def n(self) -> int:
        """Number of decision variables."""
        return len(self.lower)

    @property
    def m(self) -> int:
        """Number of constraint rows."""
        return sum(t.constraint.rows for t in self.terms)

    def _segments(self) -> list[tuple[int, int, np.ndarray | None]]:
        """``(start_a, start_b, const_a)``: ``start_a = -1`` means the fixed ``q0`` row."""
        segs = []
        for j, path in enumerate(self.paths.paths):
            prev = -1
            for v in path:
                cur = self.index[(j, v)]
                segs.append((prev, cur, self.q0[j] if prev < 0 else None))
                prev = cur
        return segs

    def objective(self, w: np.ndarray) -> float:
        """``f(w)`` [m]."""
        return float(sum(self._seg_length(w, a, b, c) for a, b, c in self._segments()))

    def gradient(self, w: np.ndarray) -> np.ndarray:
        """``df/dw``."""
        g = np.zeros(self.n)
        for a, b, c in self._segments():
            dvec = cbar_gradient(self._seg_diff(w, a, b, c), self.scale, self.delta)
            g[b : b + D] += dvec
            if a >= 0:
                g[a : a + D] -= dvec
        return g

    def _seg_diff(self, w: np.ndarray, a: int, b: int, c: np.ndarray | None) -> np.ndarray:
        """``W(b) - W(a)`` of one segment (``W(a) = c`` when ``a < 0``) ``(4,)``."""
        xa = c if a < 0 else w[a : a + D]
        return w[b : b + D] - xa

    def _seg_length(self, w: np.ndarray, a: int, b: int, c: np.ndarray | None) -> float:
        """``cbar`` of one segment [m]."""
        return float(cbar(self._seg_diff(w, a, b, c), self.scale, self.delta))

    def agent_lengths(self, w: np.ndarray) -> np.ndarray:
        """``(M,)`` smoothed path length of each agent along its waypoints [m]."""
        out = np.zeros(len(self.q0))
        segs = self._segments()
        owners = [j for j, path in enumerate(self.paths.paths) for _ in path]
        for (a, b, c), j in zip(segs, owners, strict=True):
            out[j] += self._seg_length(w, a, b, c)
        return out

    def constraints(self, w: np.ndarray) -> np.ndarray:
        """``g(w)``, shape ``(m,)``; ``<= 0`` is feasible."""
        return stack_values(self.terms, w)

    def jacobian(self, w: np.ndarray) -> np.ndarray:
        """``dg/dw``, shape ``(m, n)`` (dense: these problems are small)."""
        return stack_jacobian(self.terms, w, self.n)

    def violation(self, w: np.ndarray) -> float:
        """Max violation of constraints and bounds at ``w``."""
        g = self.constraints(w)
        bound = max(
            float(np.max(self.lower - w, initial=0.0)), float(np.max(w - self.upper, initial=0.0))
        )
        return max(float(np.max(g, initial=0.0)), bound)

    def waypoint(self, w: np.ndarray, agent: int, node: str) -> np.ndarray:
        """``W_agent(node)``."""
        s = self.index[(agent, node)]
        return w[s : s + D]

    def waypoints(self, w: np.ndarray) -> list[np.ndarray]:
        """Per agent, ``(N_j, 4)`` waypoints in path order."""
        return [
            np.array([self.waypoint(w, j, v) for v in path]).reshape(-1, D)
            for j, path in enumerate(self.paths.paths)
        ]


@dataclass(frozen=True)
class WaypointOptions:
    """Settings of the waypoint problem.

    Attributes:
        theta_scale: ``s_theta``: metres per radian of tilt in the objective [m/rad].
        delta: Smoothing of ``cbar`` [m].
        z_min: Lowest gripper height [m].
    """

    theta_scale: float = 0.1
    delta: float = 1e-3
    z_min: float = 0.0


def build_waypoint_problem(
    task: TaskGraph,
    remaining: Sequence[str],
    assign: Sequence[int],
    paths: AgentPaths,
    actors: Mapping[str, Sequence[int]],
    q0: np.ndarray,
    keypoints: Mapping[str, np.ndarray],
    offsets: Mapping[str, np.ndarray],
    options: WaypointOptions | None = None,
) -> WaypointProblem:
    """Build the waypoint NLP for one assignment (pure: no solver).

    Args:
        task: The task graph.
        remaining: ``R``, in topological order.
        assign: Agent index per subtask.
        paths: :func:`~goc_framework.planning.traversal.agent_paths` of this assignment.
        actors: Node id -> acting agents under ``assign``.
        q0: ``(M, 4)`` current configurations.
        keypoints: Observed keypoint positions [m].
        offsets: Grasp offsets ``r_k`` of keypoints held now [m].
        options: Settings; defaults when ``None``.

    Returns:
        The problem, with a heuristic initial point in ``w_guess``.
    """
    opts = options or WaypointOptions()
    index: dict[tuple[int, str], int] = {}
    for j, path in enumerate(paths.paths):
        for v in path:
            index[(j, v)] = D * len(index)
    n = D * len(index)
    model = _KeypointModel(task, remaining, actors, index, keypoints, offsets)
    terms = _node_terms(task, remaining, actors, index, model)
    terms += _edge_terms(task, remaining, actors, index, model)
    terms += _reach_terms(task, index)
    terms += _workspace_terms(task, index)
    lower = np.tile([-np.inf, -np.inf, opts.z_min, -np.pi], n // D)
    upper = np.tile([np.inf, np.inf, np.inf, np.pi], n // D)
    _workspace_bounds(task, index, lower, upper)
    prob = WaypointProblem(
        assign=tuple(int(a) for a in assign),
        paths=paths,
        q0=np.array(q0, dtype=float),
        index=index,
        terms=terms,
        lower=lower,
        upper=upper,
        scale=np.array([1.0, 1.0, 1.0, opts.theta_scale]),
        delta=opts.delta,
    )
    prob.w_guess = _heuristic_guess(task, prob, model, actors)
    prob.observed = model.observed
    return prob


class _KeypointModel:
    """The rigid-motion model ``h-bar``: each keypoint as an affine map of ``w`` per node."""

    def __init__(
        self,
        task: TaskGraph,
        remaining: Sequence[str],
        actors: Mapping[str, Sequence[int]],
        index: Mapping[tuple[int, str], int],
        keypoints: Mapping[str, np.ndarray],
        offsets: Mapping[str, np.ndarray],
    ) -> None:
        self.task = task
        self.rem = set(remaining)
        self.index = index
        self.keypoints = keypoints
        self.carried: dict[str, dict[str, int]] = {}
        self.observed: list[tuple[OperandMap, str]] = []
        self.offset: dict[str, np.ndarray] = {}
        grasp_offsets = _grasp_offsets(task)
        for e in task.edges:
            for k in e.held_keypoints:
                if e.target in self.rem:
                    holder = actors[e.target][task.hold_actor(e)]
                    self.carried.setdefault(k, {})[e.target] = index[(holder, e.target)]
        for k in self.carried:
            self.offset[k] = np.asarray(offsets.get(k, -grasp_offsets.get(k, np.zeros(3))), float)

    def operand(self, k: str, v: str) -> OperandMap:
        """Where keypoint ``k`` is at node ``v``."""
        at = self.carried.get(k, {})
        if v in at:
            return OperandMap(at[v], POINT_DIM, self.offset[k])
        before = [u for u in at if u in self.task.ancestors[v]]
        if before:
            u = max(before, key=self.task.rank.__getitem__)
            return OperandMap(at[u], POINT_DIM, self.offset[k])
        mp = OperandMap(-1, POINT_DIM, np.array(self.keypoints[k], dtype=float))
        self.observed.append((mp, k))
        return mp


def _grasp_offsets(task: TaskGraph) -> dict[str, np.ndarray]:
    return {
        c.keypoint_name: c.offset
        for node in task.nodes.values()
        for c in node.constraints
        if isinstance(c, Grasp)
    }


def _term(
    c: Constraint,
    v: str,
    node_actors: Sequence[int],
    index: Mapping[tuple[int, str], int],
    model: _KeypointModel,
    params: Mapping[str, np.ndarray],
    label: str,
) -> Term | None:
    maps = []
    for op in c.operands:
        if op.kind == "keypoint":
            maps.append(model.operand(op.ref, v))
        elif op.kind == "agent":
            j = node_actors[int(op.ref)]
            if (j, v) not in index:
                return None
            maps.append(OperandMap(index[(j, v)], D, np.zeros(D)))
        else:
            maps.append(OperandMap(-1, op.dim, np.asarray(params.get(op.ref, np.zeros(op.dim)))))
    if all(m.start < 0 for m in maps):
        return None  # constant: no waypoint changes it (see the module docstring)
    return Term(c, tuple(maps), label)


def _node_terms(task, remaining, actors, index, model) -> list[Term]:
    terms = []
    for v in remaining:
        for c in task.nodes[v].constraints:
            if c.rows and (t := _term(c, v, actors[v], index, model, {}, f"{v}:{c.type_name}")):
                terms.append(t)
    return terms


def _edge_terms(task, remaining, actors, index, model) -> list[Term]:
    rem = set(remaining)
    terms = []
    for e in task.edges:
        if e.target not in rem:
            continue
        for c in _non_hold(e):
            for v in (e.source, e.target):
                if v in rem and (
                    t := _term(
                        c,
                        v,
                        _edge_actors(e, actors),
                        index,
                        model,
                        {},
                        f"{e.source}->{e.target}@{v}",
                    )
                ):
                    terms.append(t)
    return terms


def _edge_actors(e: Edge, actors: Mapping[str, Sequence[int]]) -> Sequence[int]:
    return actors[e.source] if e.source in actors else actors[e.target]


def _non_hold(e: Edge) -> list[Constraint]:
    return [c for c in e.constraints if c.type_name != "hold"]


def _reach_terms(task: TaskGraph, index: Mapping[tuple[int, str], int]) -> list[Term]:
    terms = []
    for (j, v), s in index.items():
        a = task.agents[j]
        if a.base is not None and a.reach is not None:
            c = Reach(base=a.base, reach=a.reach)
            terms.append(Term(c, (OperandMap(s, D, np.zeros(D)),), f"{v}:reach:{a.name}"))
    return terms


def _workspace_terms(task: TaskGraph, index: Mapping[tuple[int, str], int]) -> list[Term]:
    """The shell of each agent's workspace at every node of its path (``r_min``, ``r_max``).

    The outer row is a :class:`Reach` about the shell's centre, the inner one a
    :class:`ReachHole`; a shell without a hole or without an outer bound has only the other.
    """
    terms = []
    for (j, v), s in index.items():
        a = task.agents[j]
        ws = a.workspace
        if ws is None:
            continue
        mp = (OperandMap(s, D, np.zeros(D)),)
        if np.isfinite(ws.r_max):
            c: Constraint = Reach(base=ws.centre, reach=ws.r_max)
            terms.append(Term(c, mp, f"{v}:workspace:{a.name}"))
        if ws.r_min > 0.0:
            c = ReachHole(centre=ws.centre, r_min=ws.r_min)
            terms.append(Term(c, mp, f"{v}:workspace_hole:{a.name}"))
    return terms


def _workspace_bounds(
    task: TaskGraph, index: Mapping[tuple[int, str], int], lower: np.ndarray, upper: np.ndarray
) -> None:
    """Tighten the bounds of each waypoint's position to its agent's workspace box, in place.

    Where the box and the bounds do not meet (a box below ``z_min``) the bounds win, so
    the problem keeps ``lower <= upper``; its solver then reports the violation.
    """
    for (j, _v), s in index.items():
        ws = task.agents[j].workspace
        if ws is None:
            continue
        lo, hi = ws.box
        new_lo = np.maximum(lower[s : s + 3], lo)
        new_hi = np.minimum(upper[s : s + 3], hi)
        ok = new_lo <= new_hi
        lower[s : s + 3] = np.where(ok, new_lo, lower[s : s + 3])
        upper[s : s + 3] = np.where(ok, new_hi, upper[s : s + 3])


def _heuristic_guess(
    task: TaskGraph,
    prob: WaypointProblem,
    model: _KeypointModel,
    actors: Mapping[str, Sequence[int]],
) -> np.ndarray:
    """Start from ``q0``, then, in traversal order, put grippers where grasps and ``at`` say."""
    w = np.zeros(prob.n)
    for (j, _v), s in prob.index.items():
        w[s : s + D] = prob.q0[j]
    for v in prob.paths.order:
        for c in task.nodes[v].constraints:
            if isinstance(c, Grasp):
                j = actors[v][c.actor_index]
                kp = model.operand(c.keypoint_name, v)
                target = kp.c if kp.start < 0 else w[kp.start : kp.start + 3] + kp.c
                w[prob.index[(j, v)] : prob.index[(j, v)] + 3] = target + c.offset
            elif isinstance(c, At):
                kp, tgt = model.operand(c.keypoint_name, v), model.operand(c.target, v)
                if kp.start < 0:
                    continue
                goal = tgt.c if tgt.start < 0 else w[tgt.start : tgt.start + 3] + tgt.c
                w[kp.start : kp.start + 3] = goal + c.offset - kp.c
    _into_workspaces(task, prob, w)
    return np.clip(w, prob.lower, prob.upper)


def _into_workspaces(task: TaskGraph, prob: WaypointProblem, w: np.ndarray) -> None:
    """Move each guessed waypoint into its agent's workspace, in place.

    The start is then where the shell's rows have a gradient (at the shell's centre the
    hole's row has none).
    """
    for (j, _v), s in prob.index.items():
        ws = task.agents[j].workspace
        if ws is not None:
            w[s : s + 3] = ws.project(w[s : s + 3])


def tightened(task: TaskGraph, scale: float) -> TaskGraph:
    """A copy of ``task`` whose node and edge tolerances are scaled by ``scale``.

    Planning against tightened tolerances leaves a margin for tracking error, so a plan that
    sits on the boundary of the planning tolerance still satisfies the task's own.
    """
    import dataclasses

    def scaled(c: Constraint) -> Constraint:
        if getattr(c, "tol", 0.0) > 0 and c.type_name != "hold":
            return dataclasses.replace(c, tol=c.tol * scale)  # type: ignore[type-var]
        return c

    nodes = {
        v: dataclasses.replace(n, constraints=tuple(scaled(c) for c in n.constraints))
        for v, n in task.nodes.items()
    }
    edges = tuple(
        dataclasses.replace(e, constraints=tuple(scaled(c) for c in e.constraints))
        for e in task.edges
    )
    return dataclasses.replace(task, nodes=nodes, edges=edges)


def solution_quality(problem: WaypointProblem, solution: WaypointSolution) -> tuple[float, float]:
    """``(f(w), max violation)`` of a waypoint solution, for comparisons across backends."""
    return problem.objective(solution.w), problem.violation(solution.w)

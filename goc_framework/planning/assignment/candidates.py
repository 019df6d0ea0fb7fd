"""The pieces an assignment search is made of: candidates, their solves and their scores.

A *candidate* is one assignment ``A`` with the waypoint problem of the remaining nodes ``R``
under it (:func:`candidate` builds it, :func:`solve_candidate` solves it). Candidates are
compared by their score ``sum_j L_j + balance * max_j L_j`` (per-agent path lengths of the
solved waypoints, :func:`score`); :func:`select` keeps the incumbent unless another beats
it by the hysteresis. The search that uses them is
:mod:`goc_framework.planning.assignment.search`.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from goc_framework.model.graph import TaskGraph
from goc_framework.planning.problems.waypoint import (
    WaypointOptions,
    WaypointProblem,
    build_waypoint_problem,
)
from goc_framework.planning.slots import SolveLimits, WaypointSolution, WaypointSolver
from goc_framework.planning.traversal import AgentPaths, agent_paths, sequence_holds


@dataclass
class Candidate:
    """One evaluated assignment."""

    assign: tuple[int, ...]
    actors: dict[str, tuple[int, ...]]
    paths: AgentPaths
    problem: WaypointProblem
    remaining: tuple[str, ...] = ()
    solution: WaypointSolution | None = None

    @property
    def cost(self) -> float:
        """Solved objective, or ``inf`` when unsolved or infeasible."""
        s = self.solution
        return s.objective if s is not None and s.success else float("inf")


@dataclass(frozen=True)
class SearchOptions:
    """Settings of the assignment search.

    Attributes:
        strategy: ``"model"`` (rank with the cheap cost model, solve the best few) or
            ``"exhaustive"`` (solve the NLP of every feasible candidate: the reference).
        solve_top: NLP solves per search in the ``model`` strategy.
        enumerate_below: The ``model`` strategy scores every assignment while there are at
            most this many (``M ** K_free``); beyond, local search from the incumbent and a
            greedy start.
        balance: Weight of the longest agent path in the score (a makespan proxy).
        hysteresis: A new assignment must beat the incumbent's score by this fraction.
        max_candidates: The ``exhaustive`` strategy falls back to ``model`` above this.
    """

    strategy: str = "model"
    solve_top: int = 3
    enumerate_below: int = 512
    balance: float = 0.5
    hysteresis: float = 0.02
    max_candidates: int = 4096


@dataclass
class WaypointContext:
    """Everything a waypoint problem is built from in one cycle."""

    task: TaskGraph
    remaining: tuple[str, ...]
    q0: np.ndarray
    keypoints: Mapping[str, np.ndarray]
    offsets: Mapping[str, np.ndarray]
    options: WaypointOptions


def candidate(ctx: WaypointContext, assign: Sequence[int]) -> Candidate | None:
    """Build the candidate of one assignment; ``None`` when no hold order exists."""
    task = ctx.task
    actors = {v: task.actors_of(task.nodes[v], assign) for v in ctx.remaining}
    edges = [(e.source, e.target) for e in task.edges_within(ctx.remaining)]
    extra = sequence_holds(task, ctx.remaining, edges, actors)
    if extra is None:
        return None
    paths = agent_paths(ctx.remaining, [*edges, *extra], actors, task.num_agents)
    problem = build_waypoint_problem(
        task, ctx.remaining, assign, paths, actors, ctx.q0, ctx.keypoints, ctx.offsets, ctx.options
    )
    return Candidate(tuple(int(a) for a in assign), actors, paths, problem, tuple(ctx.remaining))


def solve_candidate(
    cand: Candidate,
    solver: WaypointSolver,
    warm: Mapping[tuple[int, str], np.ndarray] | None,
    by_node: bool = False,
    deadline: float | None = None,
    limits: SolveLimits | None = None,
) -> Candidate:
    """Solve a candidate's problem from the warm start (per agent and node) or its guess.

    Args:
        cand: The candidate; its ``solution`` is set.
        solver: The waypoint slot backend.
        warm: Previous waypoints per ``(agent, node)``.
        by_node: A node that the warm start has only for another agent starts from that
            agent's waypoint (a grasp or a placement is where it is whoever does it)
            instead of the heuristic guess.
        deadline: Stop the solve at this reading of the planner's CPU clock [s]
            (``time.thread_time()`` by default;
            :meth:`~goc_framework.planning.slots.WaypointSolver.solve_until`).
        limits: The solve's other bounds (an iteration cap, an early infeasible exit;
            :meth:`~goc_framework.planning.slots.WaypointSolver.solve_within`); their
            ``deadline`` is replaced by ``deadline``.
    """
    w0 = cand.problem.w_guess.copy()
    if warm:
        nodes = {v: w for (_, v), w in warm.items()} if by_node else {}
        for (j, v), s in cand.problem.index.items():
            if (j, v) in warm:
                w0[s : s + 4] = warm[(j, v)]
            elif v in nodes:
                w0[s : s + 4] = nodes[v]
    cand.solution = solve_from(solver, cand.problem, w0, deadline, limits)
    return cand


def solve_from(
    solver: WaypointSolver,
    problem: WaypointProblem,
    w0: np.ndarray,
    deadline: float | None,
    limits: SolveLimits | None = None,
) -> WaypointSolution:
    """``problem`` solved from ``w0``, within the CPU clock's ``deadline`` [s] and ``limits``.

    ``solver.solve`` without either, ``solve_until`` with a deadline only, ``solve_within``
    (with that deadline) when ``limits`` bound anything else.
    """
    if limits is not None and (limits.max_iter is not None or limits.elastic_limit is not None):
        return solver.solve_within(problem, w0, replace(limits, deadline=deadline))
    if deadline is None:
        return solver.solve(problem, w0)
    return solver.solve_until(problem, w0, deadline)


def free_subtasks(task: TaskGraph, remaining: Sequence[str]) -> tuple[list[int], set[int]]:
    """``(free, locked)`` subtask rows: locked ones have progress, free ones none."""
    rem = set(remaining)
    active: set[int] = set()
    done: set[int] = set()
    for node in task.nodes.values():
        for k in task.subtasks_of(node):
            (active if node.id in rem else done).add(k)
    locked = active & done
    return sorted(active - locked), locked


def keep_locked(
    task: TaskGraph, remaining: Sequence[str], assign: Sequence[int], current: Sequence[int]
) -> tuple[int, ...]:
    """``assign`` with each subtask locked in ``remaining`` on its agent of ``current``."""
    _, locked = free_subtasks(task, remaining)
    return tuple(int(current[k]) if k in locked else int(a) for k, a in enumerate(assign))


def score(cand: Candidate, balance: float) -> float:
    """``sum_j L_j + balance * max_j L_j`` of a solved candidate (``inf`` if infeasible)."""
    if not np.isfinite(cand.cost):
        return float("inf")
    lengths = cand.problem.agent_lengths(cand.solution.w)  # type: ignore[union-attr]
    return float(lengths.sum() + balance * lengths.max()) if lengths.size else 0.0


def assignments(incumbent: Sequence[int], free: list[int], m: int) -> Iterator[tuple[int, ...]]:
    """Every assignment of any of ``m`` agents to the ``free`` subtasks.

    The other subtasks keep their agent of ``incumbent``; the order is lexicographic in the
    free subtasks' agents.
    """
    for combo in itertools.product(range(m), repeat=len(free)):
        a = list(incumbent)
        for k, j in zip(free, combo, strict=True):
            a[k] = j
        yield tuple(a)


def select(
    cands: Sequence[Candidate], incumbent: tuple[int, ...], options: SearchOptions
) -> Candidate | None:
    """The best-scoring feasible candidate; the incumbent wins within the hysteresis."""
    scored = [(score(c, options.balance), c) for c in cands]
    scored = [(s, c) for s, c in scored if np.isfinite(s)]
    if not scored:
        return None
    best_score, best = min(scored, key=lambda sc: sc[0])
    for s, c in scored:
        if c.assign == incumbent and s <= best_score * (1 + options.hysteresis) + 1e-9:
            return c
    return best


def reference_positions(cands: Iterable[Candidate | None]) -> dict[str, np.ndarray] | None:
    """Node id -> position of the heuristic initial point of the first candidate given.

    Args:
        cands: Candidates in order of preference (``None``: an assignment without a hold
            order); a lazy iterable builds only as many as it needs.
    """
    for c in cands:
        if c is None:
            continue
        pos: dict[str, np.ndarray] = {}
        for (_, v), s in c.problem.index.items():
            pos.setdefault(v, c.problem.w_guess[s : s + 3])
        return pos
    return None

"""Search over assignments ``A`` (paper Sec. III-C a): who does which subtask.

Subtasks with progress (some of their nodes complete) stay with their agent; the free
ones are searched. The default ``model`` strategy ranks assignments with the cheap cost
model of :mod:`goc_framework.planning.assignment.cost_model` (every assignment while there are few,
else steepest descent from the incumbent and from a greedy start), then builds and
solves the waypoint NLP of the best few plus the incumbent. The ``exhaustive`` strategy
solves the NLP of every feasible assignment (the paper's method; the reference the model
strategy is measured against). Solved candidates are compared by their score
``sum_j L_j + balance * max_j L_j`` (per-agent path lengths of the solved waypoints); the
incumbent is kept unless another beats it by ``hysteresis``.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from goc_framework.model.graph import TaskGraph
from goc_framework.planning.assignment.cost_model import AssignmentCostModel
from goc_framework.planning.problems.waypoint import (
    WaypointOptions,
    WaypointProblem,
    build_waypoint_problem,
)
from goc_framework.planning.slots import WaypointSolution, WaypointSolver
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
    cand: Candidate, solver: WaypointSolver, warm: Mapping[tuple[int, str], np.ndarray] | None
) -> Candidate:
    """Solve a candidate's problem from the warm start (per agent and node) or its guess."""
    w0 = cand.problem.w_guess.copy()
    if warm:
        for (j, v), s in cand.problem.index.items():
            if (j, v) in warm:
                w0[s : s + 4] = warm[(j, v)]
    cand.solution = solver.solve(cand.problem, w0)
    return cand


def free_subtasks(task: TaskGraph, remaining: Sequence[str]) -> tuple[list[int], set[int]]:
    """``(free, locked)`` subtask rows: locked ones have progress, free ones none."""
    rem = set(remaining)
    active, done = set(), set()
    for node in task.nodes.values():
        for k in task.subtasks_of(node):
            (active if node.id in rem else done).add(k)
    locked = active & done
    return sorted(active - locked), locked


def search(
    ctx: WaypointContext,
    solver: WaypointSolver,
    incumbent: Sequence[int],
    warm: Mapping[tuple[int, str], np.ndarray] | None,
    options: SearchOptions,
) -> tuple[Candidate | None, int]:
    """Find the best feasible assignment.

    Args:
        ctx: The cycle's problem data.
        solver: The waypoint slot backend.
        incumbent: The current assignment (locked subtasks keep their agent).
        warm: Previous waypoints per ``(agent, node)``.
        options: Search settings.

    Returns:
        The best candidate (``None`` when none is feasible) and the number of NLP solves.
    """
    free, _ = free_subtasks(ctx.task, ctx.remaining)
    m = ctx.task.num_agents
    if options.strategy == "exhaustive" and m ** len(free) <= options.max_candidates:
        return _exhaustive(ctx, solver, incumbent, free, warm, options)
    return _model_search(ctx, solver, incumbent, free, warm, options)


def score(cand: Candidate, balance: float) -> float:
    """``sum_j L_j + balance * max_j L_j`` of a solved candidate (``inf`` if infeasible)."""
    if not np.isfinite(cand.cost):
        return float("inf")
    lengths = cand.problem.agent_lengths(cand.solution.w)  # type: ignore[union-attr]
    return float(lengths.sum() + balance * lengths.max()) if lengths.size else 0.0


def _assignments(incumbent: Sequence[int], free: list[int], m: int) -> Iterator[tuple[int, ...]]:
    for combo in itertools.product(range(m), repeat=len(free)):
        a = list(incumbent)
        for k, j in zip(free, combo, strict=True):
            a[k] = j
        yield tuple(a)


def _exhaustive(
    ctx: WaypointContext,
    solver: WaypointSolver,
    incumbent: Sequence[int],
    free: list[int],
    warm: Mapping[tuple[int, str], np.ndarray] | None,
    options: SearchOptions,
) -> tuple[Candidate | None, int]:
    cands = [
        c for a in _assignments(incumbent, free, ctx.task.num_agents) if (c := candidate(ctx, a))
    ]
    for c in cands:
        solve_candidate(c, solver, warm)
    return _select(cands, tuple(incumbent), options), len(cands)


def _select(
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


def reference_positions(
    ctx: WaypointContext,
    tries: Sequence[Sequence[int]],
    built: dict[tuple[int, ...], Candidate | None] | None = None,
) -> dict[str, np.ndarray] | None:
    """Node id -> position of the heuristic initial point of the first buildable candidate.

    Args:
        ctx: The cycle's problem data.
        tries: Assignments to try, in order.
        built: Candidates already built in this search, by assignment; the ones built
            here are added (so the search does not build them again).
    """
    built = {} if built is None else built
    for assign in tries:
        c = _built(ctx, assign, built)
        if c is None:
            continue
        pos: dict[str, np.ndarray] = {}
        for (_, v), s in c.problem.index.items():
            pos.setdefault(v, c.problem.w_guess[s : s + 3])
        return pos
    return None


def _built(
    ctx: WaypointContext, assign: Sequence[int], built: dict[tuple[int, ...], Candidate | None]
) -> Candidate | None:
    """The candidate of ``assign``, built once per search (``None``: no hold order)."""
    key = tuple(int(a) for a in assign)
    if key not in built:
        built[key] = candidate(ctx, key)
    return built[key]


def _model_search(
    ctx: WaypointContext,
    solver: WaypointSolver,
    incumbent: Sequence[int],
    free: list[int],
    warm: Mapping[tuple[int, str], np.ndarray] | None,
    options: SearchOptions,
) -> tuple[Candidate | None, int]:
    m = ctx.task.num_agents
    spread = list(incumbent)
    for i, k in enumerate(free):
        spread[k] = i % m
    built: dict[tuple[int, ...], Candidate | None] = {}
    positions = reference_positions(ctx, [incumbent, spread], built)
    if positions is None:
        return None, 0
    model = AssignmentCostModel(ctx.task, ctx.remaining, ctx.q0, positions, options.balance)
    pool: dict[tuple[int, ...], float] = {tuple(incumbent): model.cost(incumbent)}
    if m ** len(free) <= options.enumerate_below:
        for a in _assignments(incumbent, free, m):
            pool[a] = model.cost(a)
    else:
        for start in (list(incumbent), model.greedy(incumbent, free)):
            a, c = model.local_search(start, free)
            pool[tuple(a)] = c
    ranked = sorted((c, a) for a, c in pool.items() if model.feasible(a))
    chosen = [a for _, a in ranked[: options.solve_top]]
    if tuple(incumbent) not in chosen:
        # solved even when the model calls it unreachable: the model's points come from
        # heuristic guesses (a keypoint where it is now, not where it will be put), and a
        # false "unreachable" must not drop the plan the agents are carrying out
        chosen.append(tuple(incumbent))
    cands = [c for a in chosen if (c := _built(ctx, a, built))]
    for c in cands:
        solve_candidate(c, solver, warm)
    return _select(cands, tuple(incumbent), options), len(cands)

"""Search over assignments ``A`` (paper Sec. III-C a): who does which subtask.

For each candidate assignment the waypoint problem is built and, when the candidate
survives, solved; the cheapest feasible solution wins. Subtasks with progress (some of
their nodes complete) stay with their agent. Candidates are enumerated while there are
at most ``max_candidates`` of them (``M ** K_free``) and ranked by the objective at the
problem's heuristic initial point; the ``solve_top`` best (or all, when ``solve_top`` is
0) are solved. Larger problems use coordinate descent from the incumbent: one subtask at
a time moves to the agent that lowers the cost most.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from goc_framework.graph import TaskGraph
from goc_framework.problems.waypoint import WaypointOptions, WaypointProblem, build_waypoint_problem
from goc_framework.slots import WaypointSolution, WaypointSolver
from goc_framework.traversal import AgentPaths, agent_paths, sequence_holds


@dataclass
class Candidate:
    """One evaluated assignment."""

    assign: tuple[int, ...]
    actors: dict[str, tuple[int, ...]]
    paths: AgentPaths
    problem: WaypointProblem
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
        max_candidates: Enumerate while ``M ** K_free`` is at most this.
        solve_top: Solve this many best-ranked candidates (0 = all).
    """

    max_candidates: int = 4096
    solve_top: int = 0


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
    return Candidate(tuple(int(a) for a in assign), actors, paths, problem)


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
        The best candidate (``None`` when none is feasible) and the number of solves.
    """
    free, _ = free_subtasks(ctx.task, ctx.remaining)
    m = ctx.task.num_agents
    if m ** len(free) <= options.max_candidates:
        return _enumerate(ctx, solver, incumbent, free, warm, options)
    return _descend(ctx, solver, incumbent, free, warm)


def _assignments(incumbent: Sequence[int], free: list[int], m: int) -> Iterator[tuple[int, ...]]:
    for combo in itertools.product(range(m), repeat=len(free)):
        a = list(incumbent)
        for k, j in zip(free, combo, strict=True):
            a[k] = j
        yield tuple(a)


def _enumerate(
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
    cands.sort(key=lambda c: c.problem.objective(c.problem.w_guess))
    top = cands if options.solve_top <= 0 else cands[: options.solve_top]
    for c in top:
        solve_candidate(c, solver, warm)
    feasible = [c for c in top if np.isfinite(c.cost)]
    return (min(feasible, key=lambda c: c.cost) if feasible else None), len(top)


def _descend(
    ctx: WaypointContext,
    solver: WaypointSolver,
    incumbent: Sequence[int],
    free: list[int],
    warm: Mapping[tuple[int, str], np.ndarray] | None,
) -> tuple[Candidate | None, int]:
    best = candidate(ctx, incumbent)
    solves = 0
    if best is not None:
        solve_candidate(best, solver, warm)
        solves += 1
    improved = True
    while improved:
        improved = False
        for k in free:
            for j in range(ctx.task.num_agents):
                a = list(best.assign if best else incumbent)
                if a[k] == j:
                    continue
                a[k] = j
                c = candidate(ctx, a)
                if c is None:
                    continue
                solve_candidate(c, solver, warm)
                solves += 1
                if c.cost < (best.cost if best else float("inf")) - 1e-9:
                    best, improved = c, True
    return (best if best is not None and np.isfinite(best.cost) else None), solves

"""Search over assignments ``A`` (paper Sec. III-C a): who does which subtask.

Subtasks with progress (some of their nodes complete) stay with their agent; the free
ones are searched. The default ``model`` strategy ranks assignments with the cheap cost
model of :mod:`goc_framework.planning.assignment.cost_model` (every assignment while there
are few, else steepest descent from the incumbent and from a greedy start), then builds
and solves the waypoint NLP of the best few plus the incumbent. The ``exhaustive``
strategy solves the NLP of every feasible assignment (the paper's method; the reference
the model strategy is measured against). Solved candidates are compared by their score
(:mod:`~goc_framework.planning.assignment.candidates`); the incumbent is kept unless
another beats it by ``hysteresis``.

The search is anytime: a :class:`SearchJob` does that work as a generator of steps (build
a candidate, solve one, score with the model, one move of the model's local search), and
the cycle runs steps while its CPU budget allows and keeps the job for the next cycle,
while the incumbent assignment drives the agents. :func:`search` runs a job to the end in
one go.

Candidates solved in different cycles are compared through the incumbent, which the cycle
solves every cycle: a candidate with score ``s_c`` solved when the incumbent scored
``i_c`` counts as ``s_c * i_now / i_c`` now. Before a candidate solved in an earlier cycle
replaces the incumbent it is solved again on the current cycle's data and must beat the
incumbent's current score by the hysteresis there: a better assignment is adopted in the
cycle whose data prove it better. A job that runs all its steps in one cycle (no budget)
makes exactly the choice of :func:`search`.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable, Generator, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from goc_framework.model.constraints.primitives import Reach, ReachHole
from goc_framework.model.graph import TaskGraph
from goc_framework.planning.assignment.candidates import (
    Candidate,
    SearchOptions,
    WaypointContext,
    assignments,
    candidate,
    free_subtasks,
    keep_locked,
    reference_positions,
    score,
    select,
    solve_candidate,
    solve_from,
)
from goc_framework.planning.assignment.cost_model import AssignmentCostModel
from goc_framework.planning.slots import SolveLimits, WaypointSolver

__all__ = [
    "STEP_KINDS",
    "Candidate",
    "SearchJob",
    "SearchOptions",
    "StepCosts",
    "WaypointContext",
    "candidate",
    "model_first",
    "score",
    "search",
    "solve_candidate",
]

log = logging.getLogger(__name__)

STEP_KINDS = ("build", "solve", "model", "descent")
"""The kinds of step a job asks leave for: build a candidate's problem, solve one, set up
the cost model (and score a chunk of assignments with it), or make one move of its local
search."""
FIRST_REPAIRS = 3
""":func:`model_first` re-runs the greedy assignment this many times at most, each time
without the agent-subtask pairs the last solve found out of reach."""
ENUMERATE_CHUNK = 256
"""Assignments scored by the cost model per ``model`` step while it enumerates them."""

SOLVE_SLICES = 4
"""A candidate's solve stopped at the step's deadline resumes from its last iterate in the
next ``solve`` steps, at most this many in all; the last one's iterate is its result."""

Allow = Callable[[str], bool]
"""``allow(kind)``: whether the job may run one more step of that kind in this cycle."""
Deadline = Callable[[], float | None]
"""``deadline()``: the reading of the job's CPU clock (:meth:`SearchJob.run`'s ``clock``,
``time.thread_time`` by default) [s] a candidate's solve is to stop at (``None``: solve it to
the end)."""
Clock = Callable[[], float]
"""A CPU clock: ``clock()`` is the planner thread's CPU time [s]."""


@dataclass
class Solved:
    """A candidate's solve: its score and the incumbent's score in the same cycle."""

    cand: Candidate
    score: float
    cycle: int
    incumbent_score: float


@dataclass
class StepCosts:
    """Estimates of each step kind's CPU time [s], learnt from the steps measured.

    ``estimate(kind)`` is ``d^r`` times the largest of the last ``window`` measurements of
    that kind, ``r`` the number of times a step of that kind was refused since it last ran
    (:meth:`refused`) and ``d`` the ``decay``. The largest, because steps of one kind vary
    (a solve that fails runs all its iterations: three to five times a successful one) and
    the budget is better kept than filled; the decay keeps one dear measurement from
    refusing that kind for ever (it would never be measured again).
    """

    window: int = 9
    decay: float = 0.8
    recent: dict[str, deque[float]] = field(default_factory=dict)
    refusals: dict[str, int] = field(default_factory=dict)

    def record(self, kind: str, seconds: float) -> None:
        """Add one measured step of ``kind`` [s]."""
        self.recent.setdefault(kind, deque(maxlen=self.window)).append(seconds)
        self.refusals[kind] = 0

    def refused(self, kind: str) -> None:
        """Note that a step of ``kind`` was refused for want of time."""
        self.refusals[kind] = self.refusals.get(kind, 0) + 1

    def estimate(self, kind: str) -> float:
        """The expected CPU time of a step of ``kind`` [s] (0 before any was measured)."""
        seen = self.recent.get(kind)
        if not seen:
            return 0.0
        return max(seen) * self.decay ** self.refusals.get(kind, 0)


class SearchJob:
    """One assignment search, worked on in steps by :meth:`run` across cycles.

    Each cycle the planner first calls :meth:`update` with that cycle's data and the
    incumbent candidate it solved on them, then :meth:`run`. When :attr:`done`,
    :attr:`result` is the chosen candidate, solved on the data of the cycle that finished
    the job (``None`` when no candidate is feasible).

    Args:
        ctx: The data of the cycle that starts the search.
        incumbent: The current assignment (locked subtasks keep their agent).
        options: Search settings.
        solver: The waypoint slot backend.
        warm_by_node: Start a candidate's node that the warm start has only under another
            agent from that agent's waypoint.
        limits: Bounds of every candidate's solve besides the step deadline (with a cycle
            budget: an early exit for a candidate that cannot be made feasible).
    """

    def __init__(
        self,
        ctx: WaypointContext,
        incumbent: tuple[int, ...],
        options: SearchOptions,
        solver: WaypointSolver,
        warm_by_node: bool = False,
        limits: SolveLimits | None = None,
    ) -> None:
        self.incumbent = tuple(int(a) for a in incumbent)
        self.current = self.incumbent
        """The assignment of the plan the agents follow (:meth:`update`'s ``main``)."""
        self.wants_plan = False
        """Set by the cycle while the agents have no feasible plan: the greedy assignment
        is solved as soon as the cost model exists (:meth:`provisional`)."""
        self.warm_by_node = warm_by_node
        """Start candidates from the warm waypoint of a node whatever its agent
        (:func:`~goc_framework.planning.assignment.candidates.solve_candidate`)."""
        self.options = options
        self.solver = solver
        self.limits = limits
        self.ctx = ctx
        self.started = ctx.remaining
        """``R`` when the job started."""
        self.warm: Mapping[tuple[int, str], np.ndarray] | None = None
        self.main: Candidate | None = None
        self.main_score = float("inf")
        self.cycle = -1
        self.cycles_idle = 0
        self.solves = 0
        self.done = False
        self.result: Candidate | None = None
        self._built: dict[tuple[int, ...], Candidate | None] = {}
        self._built_cycle: dict[tuple[int, ...], int] = {}
        self._solved: list[Solved] = []
        self._steps = self._work()
        self._next: str | None = None
        self._deadline: Deadline | None = None

    def update(
        self,
        ctx: WaypointContext,
        main: Candidate | None,
        warm: Mapping[tuple[int, str], np.ndarray] | None,
        built_now: bool,
    ) -> None:
        """Start a cycle: its data, the incumbent solved on them, the warm start.

        Args:
            ctx: This cycle's problem data.
            main: The incumbent's candidate, solved this cycle (``None``: no hold order).
            warm: Previous waypoints per ``(agent, node)``.
            built_now: ``main`` was built from ``ctx`` this cycle (not refreshed).
        """
        self.cycle += 1
        self.ctx, self.main, self.warm = ctx, main, warm
        if main is not None:
            self.current = main.assign
        self.main_score = float("inf") if main is None else score(main, self.options.balance)
        if built_now:
            self._built[self.incumbent] = main
            self._built_cycle[self.incumbent] = self.cycle
        self.solves = 0

    def run(
        self,
        allow: Allow,
        costs: StepCosts | None = None,
        deadline: Deadline | None = None,
        clock: Clock = time.thread_time,
    ) -> bool:
        """Run steps while ``allow(kind)`` permits them; ``True`` when the job is done.

        Args:
            allow: Asked before every step with its kind (:data:`STEP_KINDS`).
            costs: Where each step's measured CPU time is recorded.
            deadline: Asked before every candidate's solve: when it returns a time (a
                reading of ``clock``), the solve stops there
                (:meth:`WaypointSolver.solve_until`) and goes on in the job's next
                ``solve`` step, up to :data:`SOLVE_SLICES` steps in all.
            clock: The CPU clock each step is timed with [s].
        """
        self._deadline = deadline
        ran = False
        while not self.done:
            if self._next is None:
                self._next = self._advance()
                continue
            if not allow(self._next):
                if costs is not None:
                    costs.refused(self._next)
                break
            start = clock()
            kind = self._next
            self._next = self._advance()
            ran = True
            if costs is not None:
                costs.record(kind, clock() - start)
        self.cycles_idle = 0 if ran else self.cycles_idle + 1
        return self.done

    def _advance(self) -> str | None:
        """Run the generator to its next request; mark the job done when it returns."""
        try:
            return next(self._steps)
        except StopIteration as stop:
            self.done, self.result = True, stop.value
            return None

    def provisional(self) -> Candidate | None:
        """The best feasible candidate solved this cycle (``None`` if there is none)."""
        now = [s for s in self._solved if s.cycle == self.cycle and np.isfinite(s.score)]
        return min(now, key=lambda s: s.score).cand if now else None

    # -- the search, step by step ----------------------------------------------------------
    def _work(self) -> Generator[str, None, Candidate | None]:
        opts = self.options
        free, _ = free_subtasks(self.ctx.task, self.ctx.remaining)
        m = self.ctx.task.num_agents
        yield "model"  # the first request: the cycle has set main before this runs
        if opts.strategy == "exhaustive" and m ** len(free) <= opts.max_candidates:
            chosen = list(assignments(self.incumbent, free, m))
        else:
            ranked = yield from self._ranked(free)
            if ranked is None:
                return None
            chosen = ranked
        for a in chosen:
            if not self._is_main(a) and not self._is_solved(a):
                yield from self._build_and_solve(a)
        return (yield from self._choose())

    def _ranked(self, free: list[int]) -> Generator[str, None, list[tuple[int, ...]] | None]:
        """The cost model's best ``solve_top`` assignments, plus the incumbent."""
        opts, ctx, inc = self.options, self.ctx, self.incumbent
        m = ctx.task.num_agents
        spread = list(inc)
        for i, k in enumerate(free):
            spread[k] = i % m
        positions = reference_positions(self._candidate(tuple(a)) for a in (inc, spread))
        if positions is None:
            return None
        model = AssignmentCostModel(ctx.task, ctx.remaining, ctx.q0, positions, opts.balance)
        pool: dict[tuple[int, ...], float] = {inc: model.cost(inc)}
        if m ** len(free) <= opts.enumerate_below:
            for i, a in enumerate(assignments(inc, free, m)):
                if i and i % ENUMERATE_CHUNK == 0:
                    yield "model"
                pool[a] = model.cost(a)
        else:
            for greedy in (True, False):
                yield "descent"
                start = model.greedy(inc, free) if greedy else list(inc)
                if greedy and self.wants_plan and model.feasible(start):
                    yield from self._build_and_solve(tuple(start))
                descent = model.descend(start, free)
                while True:
                    try:
                        next(descent)
                    except StopIteration as stop:
                        a, c = stop.value
                        break
                    yield "descent"
                pool[tuple(a)] = c
        ranked = sorted((c, a) for a, c in pool.items() if model.feasible(a))
        chosen = [a for _, a in ranked[: opts.solve_top]]
        if inc not in chosen:
            # solved even when the model calls it unreachable: the model's points come from
            # heuristic guesses (a keypoint where it is now, not where it will be put), and a
            # false "unreachable" must not drop the plan the agents are carrying out
            chosen.append(inc)
        return chosen

    def _build_and_solve(self, assign: tuple[int, ...]) -> Generator[str, None, None]:
        """Build and solve the candidate of ``assign`` (a build step, one or more solves)."""
        yield "build"
        cand = self._candidate(assign)
        if cand is None:
            return
        for k in range(SOLVE_SLICES):
            yield "solve"
            now = self._candidate(assign)  # built again when an event changed R meanwhile
            if now is None:
                return
            if self._solve(now, resume=k > 0 and now is cand, last=k == SOLVE_SLICES - 1):
                return
            cand = now

    def _is_main(self, assign: tuple[int, ...]) -> bool:
        """Whether ``assign`` is the plan the cycle solves itself (``main``, when solved)."""
        assign = self._fitted(assign)
        if self.main is None:
            return assign == self.current
        return assign == self.main.assign and self.main.solution is not None

    def _is_solved(self, assign: tuple[int, ...]) -> bool:
        assign = self._fitted(assign)
        return any(s.cand.assign == assign for s in self._solved)

    def _candidate(self, assign: tuple[int, ...]) -> Candidate | None:
        """The candidate of ``assign`` on the current data, built once per job and ``R``.

        When ``R`` has changed since the job started (an event while it worked), subtasks
        that have progress now keep their agent of the current plan, and a candidate built
        for the old ``R`` is built again.
        """
        assign = self._fitted(assign)
        cand = self._built.get(assign)
        if assign not in self._built or (cand is not None and cand.remaining != self.ctx.remaining):
            self._built[assign] = candidate(self.ctx, assign)
            self._built_cycle[assign] = self.cycle
        return self._built[assign]

    def _fitted(self, assign: tuple[int, ...]) -> tuple[int, ...]:
        """``assign`` with every subtask locked in the current ``R`` on its current agent."""
        if self.ctx.remaining == self.started:
            return assign
        return keep_locked(self.ctx.task, self.ctx.remaining, assign, self.current)

    def _solve(self, cand: Candidate, resume: bool = False, last: bool = True) -> bool:
        """Solve ``cand`` on this cycle's data; keep its score beside the incumbent's.

        Args:
            cand: The candidate.
            resume: Go on from the iterate of its solve that a deadline stopped.
            last: Keep the result even if a deadline stops this solve too.

        Returns:
            Whether the solve is over (its result kept); ``False``: resume it later.
        """
        if self._built_cycle.get(cand.assign) != self.cycle:
            cand.problem.refresh(self.ctx.q0, self.ctx.keypoints)
        deadline = None if self._deadline is None else self._deadline()
        if resume and cand.solution is not None:
            cand.solution = solve_from(
                self.solver, cand.problem, cand.solution.w, deadline, self.limits
            )
        else:
            solve_candidate(
                cand,
                self.solver,
                self.warm,
                by_node=self.warm_by_node,
                deadline=deadline,
                limits=self.limits,
            )
        self.solves += 1
        assert cand.solution is not None
        if not (cand.solution.finished or last):
            return False
        self._solved.append(
            Solved(cand, score(cand, self.options.balance), self.cycle, self.main_score)
        )
        return True

    def _choose(self) -> Generator[str, None, Candidate | None]:
        """The best candidate, proven on the current cycle's data (see the module)."""
        opts = self.options
        if all(s.cycle == self.cycle for s in self._solved):
            return self._select_now()
        best = min(self._solved, key=self._now_score, default=None)
        if best is None or not np.isfinite(self._now_score(best)):
            return self._select_now()
        if best.cycle != self.cycle:
            yield "solve"
            cand = self._candidate(best.cand.assign)
            if cand is None:
                return self.main
            if cand is best.cand:  # same R: refresh it and start from its own solution
                cand.problem.refresh(self.ctx.q0, self.ctx.keypoints)
                assert cand.solution is not None
                cand.solution = self.solver.solve(cand.problem, cand.solution.w)
            else:  # built again for the current R
                solve_candidate(cand, self.solver, self.warm, by_node=self.warm_by_node)
            self.solves += 1
            best = Solved(cand, score(cand, opts.balance), self.cycle, self.main_score)
        pair = [c for c in (self.main, best.cand) if c is not None]
        return select(pair, self.current, opts)

    def _select_now(self) -> Candidate | None:
        """:func:`~goc_framework.planning.assignment.search.select` over this cycle's solves."""
        return select(self._ranked_candidates(), self.current, self.options)

    def _ranked_candidates(self) -> list[Candidate]:
        """The incumbent and every solved candidate, in the order they were chosen."""
        out = [] if self.main is None else [self.main]
        out += [s.cand for s in self._solved if s.cand is not self.main]
        return out

    def _now_score(self, solved: Solved) -> float:
        """``s_c * i_now / i_c``: a candidate's score carried to the current cycle."""
        if solved.cycle == self.cycle:
            return solved.score
        i_then, i_now = solved.incumbent_score, self.main_score
        if np.isfinite(i_then) and np.isfinite(i_now) and i_then > 0:
            return solved.score * i_now / i_then
        return solved.score


def search(
    ctx: WaypointContext,
    solver: WaypointSolver,
    incumbent: Sequence[int],
    warm: Mapping[tuple[int, str], np.ndarray] | None,
    options: SearchOptions,
    costs: StepCosts | None = None,
    clock: Clock = time.thread_time,
) -> tuple[Candidate | None, int]:
    """Find the best feasible assignment in one go (a :class:`SearchJob` run to its end).

    Args:
        ctx: The cycle's problem data.
        solver: The waypoint slot backend.
        incumbent: The current assignment (locked subtasks keep their agent).
        warm: Previous waypoints per ``(agent, node)``.
        options: Search settings.
        costs: Where each step's measured CPU time is recorded.
        clock: The CPU clock each step is timed with [s].

    Returns:
        The best candidate (``None`` when none is feasible) and the number of NLP solves.
    """
    inc = tuple(int(a) for a in incumbent)
    main = candidate(ctx, inc)
    if main is not None:
        solve_candidate(main, solver, warm)
    job = SearchJob(ctx, inc, options, solver)
    job.update(ctx, main, warm, built_now=True)
    job.run(lambda kind: True, costs, clock=clock)
    return job.result, job.solves + (main is not None)


def model_first(
    ctx: WaypointContext,
    solver: WaypointSolver,
    incumbent: Sequence[int],
    warm: Mapping[tuple[int, str], np.ndarray] | None,
    options: SearchOptions,
    costs: StepCosts | None = None,
    clock: Clock = time.thread_time,
    limits: SolveLimits | None = None,
) -> Candidate | None:
    """The cost model's best assignment, solved once: a first plan for a fraction of a search.

    The model's best are its ``options.solve_top`` cheapest assignments while there are at
    most ``options.enumerate_below``, else its greedy assignment (each free subtask, in
    topological order, to the agent it adds least to), given again up to
    :data:`FIRST_REPAIRS` times without the pairs a solve left out of reach
    (:func:`out_of_reach`; the model's reach test is a guess); then the incumbent. Their
    NLPs are solved in that order until one is feasible: one solve where the model is right.

    Args:
        ctx: The cycle's problem data.
        solver: The waypoint slot backend.
        incumbent: The current assignment (locked subtasks keep their agent).
        warm: Previous waypoints per ``(agent, node)``.
        options: Search settings.
        costs: Where the solve's measured CPU time is recorded (a ``solve`` step).
        clock: The CPU clock it is timed with [s].
        limits: The bounds of each solve.

    Returns:
        The first feasible candidate, or ``None`` when none is (the first cycle then
        searches until it has one).
    """
    inc = tuple(int(a) for a in incumbent)
    free, _ = free_subtasks(ctx.task, ctx.remaining)
    m = ctx.task.num_agents
    spread = list(inc)
    for i, k in enumerate(free):
        spread[k] = i % m
    positions = reference_positions(candidate(ctx, a) for a in (inc, tuple(spread)))
    if positions is None:
        return None
    model = AssignmentCostModel(ctx.task, ctx.remaining, ctx.q0, positions, options.balance)

    def solved(assign: tuple[int, ...]) -> Candidate | None:
        cand = candidate(ctx, assign)
        if cand is None:
            return None
        t0 = clock()
        solve_candidate(cand, solver, warm, limits=limits)
        if costs is not None:
            costs.record("solve", clock() - t0)
        return cand

    tried: set[tuple[int, ...]] = set()
    if m ** len(free) <= options.enumerate_below:
        pool = sorted((model.cost(a), a) for a in assignments(inc, free, m) if model.feasible(a))
        for _, a in pool[: options.solve_top]:
            tried.add(a)
            if (cand := solved(a)) is not None and np.isfinite(cand.cost):
                return cand
    else:
        for _ in range(FIRST_REPAIRS + 1):
            a = tuple(model.greedy(inc, free))
            if a in tried or not model.feasible(a):
                break
            tried.add(a)
            cand = solved(a)
            if cand is None:
                break
            if np.isfinite(cand.cost):
                return cand
            out = out_of_reach(cand, ctx.task)
            if not out:
                break
            for j, k in out:
                model.forbid(j, k)
    if inc not in tried and (cand := solved(inc)) is not None and np.isfinite(cand.cost):
        return cand
    return None


def out_of_reach(cand: Candidate, task: TaskGraph, tol: float = 1e-4) -> set[tuple[int, int]]:
    """``(agent, subtask)`` pairs whose waypoints a solve left outside the agent's reach.

    A reach or workspace row of ``cand``'s problem violated by more than ``tol`` [m] at its
    solution names the agent and the node of its waypoint; the node's subtasks are the ones
    the agent cannot do (the cost model's reach test is a generous guess).
    """
    if cand.solution is None:
        return set()
    w = cand.solution.w
    at = {s: key for key, s in cand.problem.index.items()}
    out: set[tuple[int, int]] = set()
    for term in cand.problem.terms:
        if not isinstance(term.constraint, Reach | ReachHole) or len(term.maps) != 1:
            continue
        key = at.get(term.maps[0].start)
        if key is None:
            continue
        if float(np.max(term.constraint.value(term.z(w)))) > tol:
            j, v = key
            out.update((j, k) for k in task.subtasks_of(task.nodes[v]))
    return out

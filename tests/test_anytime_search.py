"""The anytime assignment search: stepped over cycles it chooses what a whole search does,
and the planner keeps its search within ``planner.cycle_budget`` of CPU time.

The budget tests give the planner a virtual clock
(:class:`~test_cpu_time.VirtualClock`) that only their fake backends advance, by known
amounts, so every bound they check is exact and holds on any machine, loaded or not.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from goc_test_helpers import TICK_S, VirtualClock

from goc_framework import registry
from goc_framework.errors import ConfigError
from goc_framework.experiments.bench import make_planner
from goc_framework.experiments.episode import EpisodeResult, run_episode
from goc_framework.interfaces.planner import CycleOutput, CycleRecord
from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import TaskGraph
from goc_framework.model.task_file import load_task
from goc_framework.mpc.options import CycleOptions
from goc_framework.mpc.search_schedule import STARVED_CYCLES
from goc_framework.perception.sources import GroundTruth
from goc_framework.planning.assignment.search import (
    Candidate,
    SearchJob,
    SearchOptions,
    WaypointContext,
    candidate,
    search,
    solve_candidate,
)
from goc_framework.planning.problems.horizon import HorizonProblem
from goc_framework.planning.problems.timing import TimingProblem
from goc_framework.planning.problems.waypoint import WaypointOptions, WaypointProblem, tightened
from goc_framework.planning.slots import (
    HorizonSolution,
    HorizonSolver,
    TimingSolution,
    TimingSolver,
    WaypointSolution,
    WaypointSolver,
)


def start_context(task_name: str, seed: int = 0) -> WaypointContext:
    """The first cycle's waypoint data of a kinematic episode (all nodes remaining)."""
    task = load_task(task_name)
    world = registry.create("env", "kinematic")
    obs = world.reset(task, seed)
    plan = tightened(task, CycleOptions().plan_tol_scale)
    return WaypointContext(
        plan, plan.order, np.asarray(obs.q, float), obs.keypoints, {}, WaypointOptions()
    )


def stepped(
    ctx: WaypointContext,
    solver: WaypointSolver,
    incumbent: tuple[int, ...],
    options: SearchOptions,
    steps_per_cycle: int,
) -> tuple[SearchJob, int]:
    """Run a job ``steps_per_cycle`` steps per cycle, the incumbent solved every cycle."""
    job = SearchJob(ctx, incumbent, options, solver)
    cycles = 0
    while not job.done:
        main = candidate(ctx, job.current)
        if main is not None:
            solve_candidate(main, solver, None)
        job.update(ctx, main, None, built_now=True)
        left = [steps_per_cycle]

        def allow(kind: str, left: list[int] = left) -> bool:
            left[0] -= 1
            return left[0] >= 0

        job.run(allow)
        cycles += 1
        assert cycles < 500, "the job never finishes"
    return job, cycles


CASES = [
    ("block_stacking", (0, 0, 0), SearchOptions()),  # the model enumerates (2^3 <= 512)
    ("block_stacking", (1, 1, 1), SearchOptions("exhaustive")),
    ("multi_stacking_8x3", tuple(k % 3 for k in range(8)), SearchOptions()),  # local search
    ("multi_stacking_5x2", (1, 1, 1, 1, 1), SearchOptions(solve_top=2)),
]


@pytest.mark.parametrize(("task_name", "incumbent", "options"), CASES)
def test_a_search_stepped_over_cycles_chooses_what_a_whole_search_does(
    task_name: str, incumbent: tuple[int, ...], options: SearchOptions
) -> None:
    ctx = start_context(task_name)
    solver = registry.create("waypoint", "sqp")
    whole, _ = search(ctx, solver, incumbent, None, options)
    assert whole is not None
    one_go, cycles = stepped(ctx, solver, incumbent, options, steps_per_cycle=10**6)
    assert cycles == 1 and one_go.result is not None
    assert one_go.result.assign == whole.assign
    slow, cycles = stepped(ctx, solver, incumbent, options, steps_per_cycle=1)
    assert cycles > 3, "one step per cycle spreads the search over several cycles"
    assert slow.result is not None and slow.result.assign == whole.assign


def test_a_search_goes_on_across_an_event_and_keeps_the_new_locks() -> None:
    """R changes while the job works: its choice is a plan for the new R, locks kept."""
    start = start_context("block_stacking")
    later = WaypointContext(
        start.task,
        tuple(v for v in start.remaining if v != "grasp_red"),  # red now has progress
        start.q0,
        start.keypoints,
        start.offsets,
        start.options,
    )
    solver = registry.create("waypoint", "sqp")
    incumbent = (1, 1, 1)
    job = SearchJob(start, incumbent, SearchOptions(), solver)
    cycles = 0
    while not job.done:
        ctx = start if cycles == 0 else later
        main = candidate(ctx, job.current)
        assert main is not None
        solve_candidate(main, solver, None)
        job.update(ctx, main, None, built_now=cycles == 0)
        left = [3 if cycles == 0 else 1]  # a candidate built (and solved) on the old R

        def allow(kind: str, left: list[int] = left) -> bool:
            left[0] -= 1
            return left[0] >= 0

        job.run(allow)
        cycles += 1
        assert cycles < 500
    assert cycles > 3 and job.result is not None
    assert job.result.remaining == later.remaining
    assert job.result.assign[0] == incumbent[0], "red, with progress, stays with its agent"
    # what a whole search on the new R chooses, given the same lock
    whole, _ = search(later, solver, incumbent, None, SearchOptions())
    assert whole is not None and job.result.assign == whole.assign


def test_a_job_with_no_leave_does_no_work() -> None:
    ctx = start_context("block_stacking")
    solver = registry.create("waypoint", "sqp")
    job = SearchJob(ctx, (0, 0, 0), SearchOptions(), solver)
    for _ in range(5):
        job.update(ctx, None, None, built_now=False)
        job.run(lambda kind: False)
    assert not job.done and job.solves == 0 and job.cycles_idle == 5


EXTRA_S = 10 * TICK_S
"""Virtual CPU time of one solve of :class:`SlowSolver` [s] (about 10 ms)."""
TIMING_S = 2 * TICK_S
"""Virtual CPU time of one timing solve in a budget episode [s]."""
HORIZON_S = 1 * TICK_S
"""Virtual CPU time of one horizon solve in a budget episode [s]."""
REST_S = TIMING_S + HORIZON_S
"""A cycle's ``rest``: what its timing and horizon solves cost [s]."""
BUDGET_S = 28 * TICK_S
"""``planner.cycle_budget`` of the budget episodes [s] (about 27 ms)."""
CHUNK_S = TICK_S
"""One iteration of :class:`DearCandidates` [s] (about 1 ms)."""
DEAR_CHUNKS = 60
"""Iterations of a candidate's solve in :class:`DearCandidates` (about 60 ms)."""


class SlowSolver(WaypointSolver):
    """The default backend; every solve also does ``extra`` of virtual CPU work [s]."""

    def __init__(self, clock: VirtualClock, extra: float = EXTRA_S) -> None:
        self.inner = registry.create("waypoint", "sqp")
        self.clock, self.extra = clock, extra

    def solve(self, problem: WaypointProblem, w0: np.ndarray) -> WaypointSolution:
        self.clock.work(self.extra)
        return self.inner.solve(problem, w0)


class BusyTiming(TimingSolver):
    """The default timing backend plus :data:`TIMING_S` of virtual CPU work per solve."""

    def __init__(self, clock: VirtualClock) -> None:
        self.inner = registry.create("timing", "varpro")
        self.clock = clock

    def solve(self, problem: TimingProblem) -> TimingSolution:
        self.clock.work(TIMING_S)
        return self.inner.solve(problem)


class BusyHorizon(HorizonSolver):
    """The default horizon backend plus :data:`HORIZON_S` of virtual CPU work per solve."""

    def __init__(self, clock: VirtualClock) -> None:
        self.inner = registry.create("horizon", "piqp")
        self.clock = clock

    def solve(self, problem: HorizonProblem) -> HorizonSolution:
        self.clock.work(HORIZON_S)
        return self.inner.solve(problem)


@dataclass
class BudgetRun:
    """A budget episode: its result, every finished search, and the search per cycle.

    Attributes:
        result: The episode.
        searches: Every finished search's choice, in order.
        worked: Per cycle, the search job the planner worked on (``None``: none) and
            whether the job ran a step in that cycle.
    """

    result: EpisodeResult
    searches: list[Candidate | None]
    worked: list[tuple[SearchJob | None, bool]]


def budget_episode(solver: WaypointSolver, budget: float | None, clock: VirtualClock) -> BudgetRun:
    """Kinematic ``multi_stacking_5x2`` seed 0 with ``solver``, on the virtual ``clock``.

    The search runs in the cycles (``search_workers=0``). The timing and horizon solves
    cost :data:`REST_S` of it per cycle.
    """
    planner = registry.create(
        "planner",
        "goc_mpc",
        waypoint_solver=solver,
        timing_solver=BusyTiming(clock),
        horizon_solver=BusyHorizon(clock),
        cycle_budget=budget,
        search_workers=0,  # the search in the cycles, within the budget (a worker: its own tests)
        clocks=clock.clocks,
    )
    searches: list[Candidate | None] = []
    worked: list[tuple[SearchJob | None, bool]] = []

    class Hooked:
        """The planner with every finished search and every cycle's search work noted."""

        def __getattr__(self, name: str) -> Any:
            return getattr(planner, name)

        def reset(self, task: TaskGraph, obs: Observation) -> None:
            planner.reset(task, obs)
            planner.mpc.on_search = lambda *args: searches.append(args[-1])

        def step(self, obs: Observation) -> CycleOutput:
            job = planner.mpc.job
            cycle = -1 if job is None else job.cycle
            out = planner.step(obs)
            job = job or planner.mpc.job  # the job it found, or the one it started
            updated = job is not None and job.cycle != cycle
            ran = updated and (job.done or job.cycles_idle == 0)
            worked.append((job, ran))
            return out

    task = load_task("multi_stacking_5x2")
    world = registry.create("env", "kinematic")
    result = run_episode(world, GroundTruth(), Hooked(), task, 0, 60.0)
    return BudgetRun(result, searches, worked)


def slow_episode(budget: float | None, extra: float = EXTRA_S) -> BudgetRun:
    """:func:`budget_episode` with a :class:`SlowSolver` whose solves cost ``extra`` [s]."""
    clock = VirtualClock()
    return budget_episode(SlowSolver(clock, extra), budget, clock)


def assert_charged(records: list[CycleRecord], extra: float) -> None:
    """Every cycle's CPU time is what its solves charged: the planner reads only the clock.

    ``extra`` per waypoint solve (the incumbent's and the search's) and :data:`REST_S`.
    """
    for i, rec in enumerate(records):
        assert rec.cpu["total"] == rec.solves * extra + REST_S, i


def test_the_budget_bounds_the_cycles_of_a_slow_solver() -> None:
    free, budgeted = slow_episode(None), slow_episode(BUDGET_S)
    assert free.result.metrics["success"] and budgeted.result.metrics["success"]
    assert_charged(free.result.records, EXTRA_S)
    assert_charged(budgeted.result.records, EXTRA_S)
    # A search step starts when c + e_kind + e_rest <= B (CpuBudget.allow); a solve costs
    # EXTRA_S and nothing else does, so a cycle's solves (the incumbent's first) stop at
    # the most n with n * EXTRA_S + REST_S <= B: every cycle within the budget, exactly.
    # (The first cycle has no rest estimate yet: n * EXTRA_S <= B, the same n here.)
    most = int((BUDGET_S - REST_S) // EXTRA_S)
    assert most == int(BUDGET_S // EXTRA_S) == 2
    solves = [r.solves for r in budgeted.result.records]
    cpu = [r.cpu["total"] for r in budgeted.result.records]
    assert max(cpu) <= BUDGET_S, f"a cycle took {max(cpu):.4f} s of {BUDGET_S:.4f} s"
    assert max(solves) == most, "the search fills the budget as far as the rule lets it"
    assert max(cpu) == most * EXTRA_S + REST_S
    # the same episode without a budget runs whole searches in one cycle, beyond it
    whole = max(r.solves for r in free.result.records)
    assert whole > most
    assert max(r.cpu["total"] for r in free.result.records) == whole * EXTRA_S + REST_S
    assert whole * EXTRA_S + REST_S > BUDGET_S
    # and the budgeted search still finishes its searches (spread over cycles)
    assert len(budgeted.searches) >= len(free.searches) // 2 > 0


class DearCandidates(WaypointSolver):
    """The default backend, but a candidate's solve (``solve_until``) first needs
    :data:`DEAR_CHUNKS` iterations of :data:`CHUNK_S` virtual CPU time each; with ``stops``
    it stops at the deadline (after one iteration at least) and the iterations left are
    kept for the solve that resumes it (the problem is the same object)."""

    def __init__(self, clock: VirtualClock, stops: bool) -> None:
        self.inner = registry.create("waypoint", "sqp")
        self.clock, self.stops = clock, stops
        self.left: dict[int, int] = {}
        self.slices: list[int] = []

    def solve(self, problem: WaypointProblem, w0: np.ndarray) -> WaypointSolution:
        return self.inner.solve(problem, w0)

    def solve_until(
        self, problem: WaypointProblem, w0: np.ndarray, deadline: float
    ) -> WaypointSolution:
        left = self.left.get(id(problem), DEAR_CHUNKS)
        chunks = 0
        while left > 0 and (not self.stops or not chunks or self.clock.cpu() < deadline):
            self.clock.work(CHUNK_S)
            left, chunks = left - 1, chunks + 1
        self.left[id(problem)] = left
        if left > 0:
            self.slices.append(chunks)
            return WaypointSolution(False, w0.copy(), np.inf, np.inf, chunks, finished=False)
        self.left.pop(id(problem))
        return self.inner.solve(problem, w0)


def dear_episode(stops: bool) -> tuple[BudgetRun, DearCandidates]:
    clock = VirtualClock()
    solver = DearCandidates(clock, stops)
    return budget_episode(solver, BUDGET_S, clock), solver


def test_a_candidate_solve_longer_than_the_budget_is_cut_and_resumed() -> None:
    cut, solver = dear_episode(stops=True)
    whole, _ = dear_episode(stops=False)
    assert cut.result.metrics["success"] and whole.result.metrics["success"]
    assert cut.searches, "searches finish"
    # A 60-iteration solve in a 28-iteration budget stops at the deadline, cpu0 + B - e_rest
    # (CpuBudget.allow), and resumes in later cycles. A solve starts only where
    # c + e_solve + e_rest <= B, so at or before the deadline, and runs one iteration at
    # least: no cycle passes the budget by more than one iteration. (The first cycle has
    # no rest estimate yet, its deadline is cpu0 + B: it may pass it by REST_S more.)
    cpu = [r.cpu["total"] for r in cut.result.records]
    assert cpu[0] <= BUDGET_S + CHUNK_S + REST_S
    assert max(cpu[1:]) <= BUDGET_S + CHUNK_S, f"a cycle took {max(cpu[1:]):.4f} s"
    # here the incumbent's solve costs nothing and a cut solve starts with its cycle, so
    # every cut solve stops exactly at its deadline: B - e_rest after the cycle began (B in
    # the first cycle, which starts the search before any rest was measured)
    assert solver.slices, "some candidate solves were stopped at their deadline"
    first, *later = solver.slices
    assert first in {round((BUDGET_S - REST_S) / CHUNK_S), round(BUDGET_S / CHUNK_S)}
    assert set(later) == {round((BUDGET_S - REST_S) / CHUNK_S)}
    # solved whole, a candidate's solve takes a cycle past twice the budget
    assert max(r.cpu["total"] for r in whole.result.records) == DEAR_CHUNKS * CHUNK_S + REST_S
    assert DEAR_CHUNKS * CHUNK_S > 2 * BUDGET_S


def test_a_search_starved_by_its_cycles_still_goes_on(caplog: pytest.LogCaptureFixture) -> None:
    # every solve alone is over the budget: no search step ever fits it
    budget = 6 * TICK_S
    assert budget < EXTRA_S
    with caplog.at_level(logging.WARNING, logger="goc_framework.mpc.search_schedule"):
        run = slow_episode(budget)
    assert run.result.metrics["success"]
    assert run.searches, "searches finish, a step every few cycles"
    assert sum("no room" in r.getMessage() for r in caplog.records) == 1
    records = run.result.records
    assert_charged(records, EXTRA_S)
    assert min(r.cpu["total"] for r in records) > budget  # the cycles' own solves are over it
    # A job gets a step after STARVED_CYCLES cycles without one (the cycle that starts it
    # is its first), and only then: one step every STARVED_CYCLES + 1 cycles.
    first: dict[int, int] = {}
    steps: dict[int, list[int]] = {}
    for i, (job, ran) in enumerate(run.worked):
        if job is not None:
            first.setdefault(id(job), i)
            steps.setdefault(id(job), []).extend([i] if ran else [])
    assert any(len(cycles) > 1 for cycles in steps.values()), "a job steps over many cycles"
    for key, cycles in steps.items():
        period = STARVED_CYCLES + 1
        assert cycles == [first[key] + STARVED_CYCLES + k * period for k in range(len(cycles))]


@pytest.mark.parametrize("bad", [0, -0.01, float("inf"), float("nan"), "fast", True])
def test_a_bad_cycle_budget_is_named(bad: object) -> None:
    with pytest.raises(ConfigError, match=r"planner\.cycle_budget.*null"):
        CycleOptions(cycle_budget=bad)  # type: ignore[arg-type]


def test_the_default_budget_fits_a_camera_frame() -> None:
    budget = CycleOptions().cycle_budget
    assert budget is not None and 0 < budget < 1 / 30
    assert CycleOptions(cycle_budget=None).cycle_budget is None
    assert make_planner(cycle_budget=None).options.cycle_budget is None

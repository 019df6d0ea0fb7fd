"""The anytime assignment search: stepped over cycles it chooses what a whole search does,
and the planner keeps its search within ``planner.cycle_budget`` of CPU time."""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
import pytest

from goc_framework import registry
from goc_framework.errors import ConfigError
from goc_framework.experiments.bench import make_planner
from goc_framework.experiments.episode import EpisodeResult, run_episode
from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import TaskGraph
from goc_framework.model.task_file import load_task
from goc_framework.mpc.options import CycleOptions
from goc_framework.perception.sources import GroundTruth
from goc_framework.planning.assignment.search import (
    SearchJob,
    SearchOptions,
    WaypointContext,
    candidate,
    search,
    solve_candidate,
)
from goc_framework.planning.problems.waypoint import WaypointOptions, WaypointProblem, tightened
from goc_framework.planning.slots import WaypointSolution, WaypointSolver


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


class SlowSolver(WaypointSolver):
    """The default backend plus ``extra`` seconds of CPU per solve (busy, on this thread)."""

    def __init__(self, extra: float) -> None:
        self.inner = registry.create("waypoint", "sqp")
        self.extra = extra

    def solve(self, problem: WaypointProblem, w0: np.ndarray) -> WaypointSolution:
        end = time.thread_time() + self.extra
        while time.thread_time() < end:
            pass
        return self.inner.solve(problem, w0)


def budget_episode(
    solver: WaypointSolver, budget: float | None
) -> tuple[EpisodeResult, list[object]]:
    """Kinematic ``multi_stacking_5x2`` seed 0 with ``solver``; every finished search."""
    planner = registry.create(
        "planner",
        "goc_mpc",
        waypoint_solver=solver,
        timing_solver=registry.create("timing", "varpro"),
        horizon_solver=registry.create("horizon", "piqp"),
        cycle_budget=budget,
    )
    searches: list[object] = []

    class Hooked:
        """The planner with every finished search counted."""

        def __getattr__(self, name: str) -> Any:
            return getattr(planner, name)

        def reset(self, task: TaskGraph, obs: Observation) -> None:
            planner.reset(task, obs)
            planner.mpc.on_search = lambda *args: searches.append(args[-1])

    task = load_task("multi_stacking_5x2")
    world = registry.create("env", "kinematic")
    return run_episode(world, GroundTruth(), Hooked(), task, 0, 60.0), searches


def slow_episode(budget: float | None, extra: float) -> tuple[EpisodeResult, list[object]]:
    return budget_episode(SlowSolver(extra), budget)


def test_the_budget_bounds_the_cycles_of_a_slow_solver() -> None:
    extra, budget = 0.008, 0.028
    free, free_searches = slow_episode(None, extra)
    budgeted, searches = slow_episode(budget, extra)
    assert free.metrics["success"] and budgeted.metrics["success"]
    cpu = np.array([r.cpu["total"] for r in budgeted.records])
    many = [r for r in budgeted.records[1:] if r.solves > 1]
    assert many, "some cycles ran search solves beside the incumbent's"
    # a search step starts only when its estimate fits; a solve costs extra + the SQP's own
    # time, so a cycle may pass the budget by what one solve varies (well under `extra`).
    # The first cycle has no estimates yet (nothing measured), so it is left out.
    pairs = list(zip(cpu, budgeted.records, strict=True))[1:]
    over = [float(c) for c, r in pairs if r.solves > 1]
    assert max(over) <= budget + extra, f"search cycles took up to {max(over):.4f} s"
    # the same episode without a budget runs whole searches in one cycle, far beyond it
    free_cpu = max(r.cpu["total"] for r in free.records[1:] if r.solves > 1)
    assert free_cpu > budget + extra
    # and the budgeted search still finishes its searches (spread over cycles)
    assert len(searches) >= len(free_searches) // 2 > 0


class DearCandidates(WaypointSolver):
    """The default backend, but a candidate's solve (``solve_until``) first needs ``extra``
    seconds of CPU, done in 1 ms iterations; with ``stops`` it stops at the deadline and the
    work left is kept for the solve that resumes it (the problem is the same object)."""

    def __init__(self, extra: float, stops: bool) -> None:
        self.inner = registry.create("waypoint", "sqp")
        self.extra, self.stops = extra, stops
        self.left: dict[int, float] = {}
        self.slices: list[int] = []

    def solve(self, problem: WaypointProblem, w0: np.ndarray) -> WaypointSolution:
        return self.inner.solve(problem, w0)

    def solve_until(
        self, problem: WaypointProblem, w0: np.ndarray, deadline: float
    ) -> WaypointSolution:
        left = self.left.get(id(problem), self.extra)
        chunks = 0
        while left > 0 and (not self.stops or not chunks or time.thread_time() < deadline):
            end = time.thread_time() + 1e-3
            while time.thread_time() < end:
                pass
            left, chunks = left - 1e-3, chunks + 1
        self.left[id(problem)] = left
        if left > 0:
            self.slices.append(chunks)
            return WaypointSolution(False, w0.copy(), np.inf, np.inf, chunks, finished=False)
        self.left.pop(id(problem))
        return self.inner.solve(problem, w0)


def dear_episode(stops: bool) -> tuple[EpisodeResult, list[object], DearCandidates]:
    solver = DearCandidates(0.06, stops)
    return (*budget_episode(solver, 0.028), solver)


def test_a_candidate_solve_longer_than_the_budget_is_cut_and_resumed() -> None:
    budget = 0.028
    cut, cut_searches, solver = dear_episode(stops=True)
    whole, _, _ = dear_episode(stops=False)
    assert cut.metrics["success"] and whole.metrics["success"]
    assert cut_searches, "searches finish"
    assert solver.slices, "some candidate solves were stopped at their deadline"
    # a 60 ms candidate solve in a 28 ms budget: stopped at the deadline (1 ms iterations)
    # and resumed in later cycles, so no cycle passes the budget by more than an iteration
    # and what the timing and horizon solves vary beyond their estimate (a few ms; more on
    # a loaded machine)
    cpu = [r.cpu["total"] for r in cut.records[1:]]
    assert max(cpu) <= budget + 0.008, f"a cycle took {max(cpu):.4f} s"
    # solved whole, the same candidates take cycles far past the budget
    assert max(r.cpu["total"] for r in whole.records[1:]) > budget + 0.03


def test_a_search_starved_by_its_cycles_still_goes_on(caplog: pytest.LogCaptureFixture) -> None:
    # every solve alone is over the budget: no search step ever fits it
    budget = 0.006
    with caplog.at_level(logging.WARNING, logger="goc_framework.mpc.cycle"):
        result, searches = slow_episode(budget, extra=0.008)
    assert result.metrics["success"]
    assert searches, "searches finish, a step every few cycles"
    assert sum("no room" in r.getMessage() for r in caplog.records) == 1
    cpu = [r.cpu["total"] for r in result.records[1:]]
    assert min(cpu) > budget  # the cycles' own solves are over it, as intended


@pytest.mark.parametrize("bad", [0, -0.01, float("inf"), float("nan"), "fast", True])
def test_a_bad_cycle_budget_is_named(bad: object) -> None:
    with pytest.raises(ConfigError, match=r"planner\.cycle_budget.*null"):
        CycleOptions(cycle_budget=bad)  # type: ignore[arg-type]


def test_the_default_budget_fits_a_camera_frame() -> None:
    budget = CycleOptions().cycle_budget
    assert budget is not None and 0 < budget < 1 / 30
    assert CycleOptions(cycle_budget=None).cycle_budget is None
    assert make_planner(cycle_budget=None).options.cycle_budget is None

"""The assignment search in a worker process (``planner.search_workers``).

The protocol is tested with a gated backend: in the worker process its solves wait until the
test opens a gate (a ``multiprocessing.Event``), so the order of events is fixed by the test
and nothing depends on how fast either process runs. A gate never opened would leave the
worker waiting; it gives up after :data:`GATE_WAIT_S` and records that it did, and the
tests assert it never had to (no test asserts a duration).
"""

from __future__ import annotations

import logging
import os
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_anytime_search import start_context

from goc_framework import registry
from goc_framework.errors import ConfigError, GocError
from goc_framework.experiments.episode import run_episode
from goc_framework.interfaces.planner import CycleOutput
from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import TaskGraph
from goc_framework.model.task_file import load_task
from goc_framework.mpc import options as options_module
from goc_framework.mpc.options import CycleOptions
from goc_framework.mpc.search_schedule import CANDIDATE_LIMITS
from goc_framework.mpc.search_worker import SearchReply, SearchWorker, in_worker
from goc_framework.perception.sources import GroundTruth
from goc_framework.planning.assignment.candidates import (
    SearchOptions,
    WaypointContext,
    candidate,
    free_subtasks,
    solve_candidate,
)
from goc_framework.planning.assignment.search import SearchJob
from goc_framework.planning.problems.waypoint import WaypointProblem
from goc_framework.planning.slots import SolveLimits, WaypointSolution, WaypointSolver

GATE_WAIT_S = 300.0
"""How long a gated solve in the worker waits for its gate before it gives up [s]."""
REPLY_POLLS = 30_000
"""Polls (10 ms apart) a test waits for a reply before it fails instead of hanging."""


class GatedSolver(WaypointSolver):
    """The default backend; in a worker process every solve first waits for a gate file.

    The test opens the gate (:meth:`open`). A solve that gave up waiting
    (:data:`GATE_WAIT_S`) writes a mark file (:attr:`timed_out`): a test whose control
    thread waited for the worker would leave one.
    """

    name = "gated"

    def __init__(self, where: Path) -> None:
        self.inner = registry.create("waypoint", "sqp")
        self.gate, self.mark = where / "gate", where / "timed_out"

    def open(self) -> None:
        self.gate.touch()

    @property
    def timed_out(self) -> bool:
        return self.mark.exists()

    def solve(self, problem: WaypointProblem, w0: np.ndarray) -> WaypointSolution:
        if in_worker() and not self._wait():
            self.mark.touch()
        return self.inner.solve(problem, w0)

    def _wait(self) -> bool:
        for _ in range(int(GATE_WAIT_S / 0.01)):
            if self.gate.exists():
                return True
            time.sleep(0.01)
        return False


def wait_reply(worker: SearchWorker) -> SearchReply:
    """Poll ``worker`` until its reply comes (fails after :data:`REPLY_POLLS` polls)."""
    for _ in range(REPLY_POLLS):
        reply = worker.poll()
        if reply is not None:
            return reply
        time.sleep(0.01)
    raise AssertionError("the search worker never replied")


def in_thread_choice(ctx: WaypointContext, inc: tuple[int, ...]) -> tuple[int, ...] | None:
    """What the same search chooses run to its end in this process."""
    solver = registry.create("waypoint", "sqp")
    main = candidate(ctx, inc)
    if main is not None:
        solve_candidate(main, solver, {})
    job = SearchJob(ctx, inc, SearchOptions(), solver, warm_by_node=True, limits=CANDIDATE_LIMITS)
    job.update(ctx, main, {}, built_now=True)
    job.run(lambda kind: True)
    return None if job.result is None else job.result.assign


def test_a_worker_chooses_what_the_search_in_the_thread_chooses() -> None:
    ctx = start_context("multi_stacking_5x3")
    inc = (0,) * len(ctx.task.subtasks)
    worker = SearchWorker(registry.create("waypoint", "sqp"), SearchOptions(), CANDIDATE_LIMITS)
    try:
        worker.start(ctx, inc, {}, 0)
        reply = wait_reply(worker)
    finally:
        worker.close()
    assert reply.assign is not None and reply.assign == in_thread_choice(ctx, inc)
    assert reply.remaining == ctx.remaining
    assert reply.solves >= 1 and np.isfinite(reply.score)
    assert set(reply.warm) == set(candidate(ctx, reply.assign).problem.index)  # type: ignore[union-attr]


def test_an_urgent_search_sends_its_first_feasible_candidate_before_its_choice() -> None:
    ctx = start_context("multi_stacking_20x6", seed=1)  # 6^20: greedy (feasible), then descent
    inc = (0,) * len(ctx.task.subtasks)
    worker = SearchWorker(registry.create("waypoint", "sqp"), SearchOptions(), CANDIDATE_LIMITS)
    try:
        worker.start(ctx, inc, {}, 0, urgent=True)
        first = wait_reply(worker)
        assert not first.final and worker.busy, "the search goes on after its first plan"
        assert first.assign is not None and np.isfinite(first.score)
        last = wait_reply(worker)
    finally:
        worker.close()
    assert last.final and not worker.busy
    assert last.assign is not None and last.score <= first.score * (1 + 1e-9)
    assert last.solves > first.solves


def after_first_grasp(ctx: WaypointContext) -> WaypointContext:
    """``ctx`` with its first node complete (its subtask now locked to its agent)."""
    first = ctx.remaining[0]
    rest = tuple(v for v in ctx.remaining if v != first)
    return WaypointContext(ctx.task, rest, ctx.q0, ctx.keypoints, ctx.offsets, ctx.options)


def test_an_event_while_the_worker_solves_goes_on_with_the_new_r(tmp_path: Path) -> None:
    ctx = start_context("multi_stacking_5x3")
    inc = (1,) * len(ctx.task.subtasks)
    solver = GatedSolver(tmp_path)
    worker = SearchWorker(solver, SearchOptions(), CANDIDATE_LIMITS)
    try:
        worker.start(ctx, inc, {}, 0)
        moved = after_first_grasp(ctx)
        worker.update(moved, inc, {}, 1)  # the worker is stuck in its first solve meanwhile
        assert worker.poll() is None and worker.busy
        solver.open()
        reply = wait_reply(worker)
    finally:
        worker.close()
    assert not solver.timed_out
    assert reply.remaining == moved.remaining, "the search went on with the new R"
    _, locked = free_subtasks(moved.task, moved.remaining)
    assert locked and reply.assign is not None
    assert all(reply.assign[k] == inc[k] for k in locked), "a started subtask keeps its agent"
    assert reply.assign == in_thread_choice(moved, inc)


def test_close_stops_a_worker_that_ignores_ctrl_c() -> None:
    worker = SearchWorker(registry.create("waypoint", "sqp"), SearchOptions(), CANDIDATE_LIMITS)
    ctx = start_context("multi_stacking_5x2")
    worker.start(ctx, (0,) * 5, {}, 0)
    assert wait_reply(worker).assign is not None  # the worker is at work now
    os.kill(worker.process.pid, signal.SIGINT)  # Ctrl-C reaches the whole process group
    worker.start(ctx, (1,) * 5, {}, 0)
    assert wait_reply(worker).assign is not None, "the worker outlived the SIGINT"
    worker.close()
    assert worker.process.poll() == 0


class Unpicklable(WaypointSolver):
    """A backend that cannot be sent to another process (it holds a lambda)."""

    name = "unpicklable"

    def __init__(self) -> None:
        self.inner = registry.create("waypoint", "sqp")
        self.hook = lambda: None

    def solve(self, problem: WaypointProblem, w0: np.ndarray) -> WaypointSolution:
        return self.inner.solve(problem, w0)


def test_a_solver_that_cannot_reach_a_worker_is_named() -> None:
    with pytest.raises(GocError, match=r"Unpicklable.*search_workers=0"):
        SearchWorker(Unpicklable(), SearchOptions(), SolveLimits())


class Gates:
    """A planner whose cycles run a script: ``actions[cycle](planner)`` before the cycle."""

    def __init__(self, planner: Any, actions: dict[int, Any]) -> None:
        self.planner, self.actions = planner, actions
        self.cycles = 0
        self.busy: list[bool] = []
        self.pids: set[int] = set()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.planner, name)

    def reset(self, task: TaskGraph, obs: Observation) -> None:
        self.planner.reset(task, obs)

    def step(self, obs: Observation) -> CycleOutput:
        if (action := self.actions.get(self.cycles)) is not None:
            action(self.planner)
        out = self.planner.step(obs)
        worker = self.planner.mpc.schedule.worker
        self.busy.append(worker is not None and worker.busy)
        if worker is not None:
            self.pids.add(worker.process.pid)
        self.cycles += 1
        return out

    def close(self) -> None:
        self.planner.close()

    @property
    def done(self) -> bool:
        return bool(self.planner.done)


def gated_episode(solver: GatedSolver, actions: dict[int, Any], task: str) -> tuple[Any, Gates]:
    """A kinematic episode of ``task`` with one search worker and ``solver``."""
    planner = registry.create(
        "planner",
        "goc_mpc",
        waypoint_solver=solver,
        timing_solver=registry.create("timing", "varpro"),
        horizon_solver=registry.create("horizon", "piqp"),
        search_workers=1,
    )
    gates = Gates(planner, actions)
    world = registry.create("env", "kinematic")
    result = run_episode(world, GroundTruth(), gates, load_task(task), 0, 60.0)
    return result, gates


def test_a_slow_worker_never_delays_a_cycle(tmp_path: Path) -> None:
    solver = GatedSolver(tmp_path)
    held = 60  # the gate opens before this cycle
    result, gates = gated_episode(solver, {held: lambda p: solver.open()}, "multi_stacking_5x2")
    assert not solver.timed_out, "a cycle waited for the worker"
    first = gates.busy.index(True)  # the first search sent to the worker (an event, a period)
    assert first <= held - 20, "the worker had a search for 20 cycles at least"
    assert all(gates.busy[first:held]), "the worker was at that search all along"
    assert not any(r.failures for r in result.records[:held]), "the incumbent drove the arms"
    assert result.metrics["success"]


def kill_worker(planner: Any) -> None:
    worker = planner.mpc.schedule.worker
    os.kill(worker.process.pid, signal.SIGKILL)
    worker.process.wait()


def test_a_worker_killed_mid_search_is_replaced(
    caplog: pytest.LogCaptureFixture, tmp_path: Path
) -> None:
    solver = GatedSolver(tmp_path)
    script = {5: kill_worker, 10: lambda p: solver.open()}
    with caplog.at_level(logging.WARNING, logger="goc_framework.mpc.search_schedule"):
        result, gates = gated_episode(solver, script, "multi_stacking_5x2")
    assert result.metrics["success"]
    assert len(gates.pids) == 2, "a new worker took the lost one's place"
    assert any("starting a new search worker" in r.getMessage() for r in caplog.records)
    assert not solver.timed_out


def test_the_episode_stops_its_worker(tmp_path: Path) -> None:
    solver = GatedSolver(tmp_path)
    solver.open()
    seen: list[Any] = []
    result, _ = gated_episode(
        solver, {3: lambda p: seen.append(p.mpc.schedule.worker)}, "multi_stacking_5x2"
    )
    assert result.metrics["success"] and seen
    assert seen[0].process.poll() is not None


@pytest.mark.parametrize("bad", [2, -1, "two", True, 1.0])
def test_a_bad_worker_count_is_named(bad: object) -> None:
    with pytest.raises(ConfigError, match=r"planner.search_workers.*valid: 0, 1, 'auto'"):
        CycleOptions(search_workers=bad)  # type: ignore[arg-type]


def test_no_worker_by_default() -> None:
    assert CycleOptions().workers == 0


@pytest.mark.parametrize(("cores", "budget", "want"), [(2, 0.025, 1), (1, 0.025, 0), (2, None, 0)])
def test_auto_takes_a_worker_where_there_is_a_second_core(
    monkeypatch: pytest.MonkeyPatch, cores: int, budget: float | None, want: int
) -> None:
    monkeypatch.setattr(options_module, "available_cores", lambda: cores)
    assert CycleOptions(cycle_budget=budget, search_workers="auto").workers == want
    assert CycleOptions(cycle_budget=budget, search_workers=0).workers == 0

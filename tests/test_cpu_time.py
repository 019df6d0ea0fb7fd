"""CPU-time accounting: each cycle's wall and thread CPU time, per stage, and their statistics.

The oracles are what the clocks must show, not how fast anything runs: the planners measure
with clocks they are given (:class:`~goc_framework.interfaces.planner.Clocks`), and these
tests give them a :class:`VirtualClock` that only the tests' fake backends advance, by known
amounts. A stage that does a known amount of busy work records exactly that much CPU and
wall time; a stage that waits records the wait as wall time and not as CPU time; nothing
depends on how fast the machine is or how busy it is.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from goc_test_helpers import TICK_S, VirtualClock

from goc_framework import load_task, registry
from goc_framework.experiments.bench import make_planner
from goc_framework.experiments.episode import run_episode
from goc_framework.experiments.metrics import CSV_FIELDS, summarize, write_outputs
from goc_framework.experiments.plots import cycle_times
from goc_framework.interfaces.planner import SYSTEM_CLOCKS, CycleRecord, stamp
from goc_framework.perception.sources import GroundTruth
from goc_framework.planning.problems.waypoint import WaypointProblem
from goc_framework.planning.slots import (
    HorizonSolver,
    TimingSolver,
    WaypointSolution,
    WaypointSolver,
)

BURN_S = 20 * TICK_S
"""CPU time the busy stage does per call [s]."""
SLEEP_S = 30 * TICK_S
"""Wall time the waiting stage waits per call [s]."""
SOLVE_S = 4 * TICK_S
"""CPU time of one waypoint solve [s]."""
STAGES = {"waypoint", "timing", "horizon", "total"}
OLD_CSV_FIELDS = (
    "cycle",
    "t",
    "total_s",
    "waypoint_s",
    "timing_s",
    "horizon_s",
    "solves",
    "assignment",
    "remaining",
    "n_remaining",
    "events",
    "failures",
)
"""The columns of ``cycles.csv`` before CPU accounting, in their order."""


def burn(cpu_s: float) -> None:
    """Busy-loop until this thread's CPU time has advanced by ``cpu_s`` [s] (real clock)."""
    start = time.thread_time()
    while time.thread_time() - start < cpu_s:
        pass


class ChargedWaypoint(WaypointSolver):
    """The default waypoint backend; every solve does :data:`SOLVE_S` of virtual work."""

    def __init__(self, clock: VirtualClock) -> None:
        self.inner = registry.create("waypoint", "sqp")
        self.clock = clock

    def solve(self, problem: WaypointProblem, w0: np.ndarray) -> WaypointSolution:
        self.clock.work(SOLVE_S)
        return self.inner.solve(problem, w0)


class BurningTiming(TimingSolver):
    """A timing backend that does :data:`BURN_S` of virtual work before solving."""

    def __init__(self, inner: TimingSolver, clock: VirtualClock) -> None:
        self.inner, self.clock = inner, clock

    def solve(self, problem: Any) -> Any:
        self.clock.work(BURN_S)
        return self.inner.solve(problem)


class SleepingHorizon(HorizonSolver):
    """A horizon backend that waits :data:`SLEEP_S` (virtual) before solving."""

    def __init__(self, inner: HorizonSolver, clock: VirtualClock) -> None:
        self.inner, self.clock = inner, clock

    def solve(self, problem: Any) -> Any:
        self.clock.wait(SLEEP_S)
        return self.inner.solve(problem)


def short_episode(planner: Any, max_time: float = 0.12) -> list[CycleRecord]:
    """A few cycles of kinematic block stacking with ``planner``."""
    world = registry.create("env", "kinematic")
    task = load_task("block_stacking")
    return run_episode(world, GroundTruth(), planner, task, 0, max_time).records


def assert_clocks(rec: CycleRecord) -> None:
    """CPU times have the wall times' keys; no span's CPU time exceeds its wall time."""
    assert set(rec.cpu) == set(rec.times)
    for key, cpu in rec.cpu.items():
        assert 0.0 <= cpu <= rec.times[key], key
    stages = [rec.cpu[k] for k in ("waypoint", "timing", "horizon") if k in rec.cpu]
    assert sum(stages) <= rec.cpu["total"]  # disjoint spans inside the total


def test_goc_mpc_records_cpu_beside_wall_per_slot() -> None:
    clock = VirtualClock()
    planner = registry.create(
        "planner",
        "goc_mpc",
        waypoint_solver=ChargedWaypoint(clock),
        timing_solver=BurningTiming(registry.create("timing", "varpro"), clock),
        horizon_solver=SleepingHorizon(registry.create("horizon", "piqp"), clock),
        clocks=clock.clocks,
    )
    records = short_episode(planner)
    assert len(records) >= 2
    for rec in records:
        assert set(rec.times) == STAGES
        assert_clocks(rec)
        # every waypoint solve of the cycle (the incumbent's, the search's) is in its slot
        assert rec.solves >= 1
        assert rec.cpu["waypoint"] == rec.times["waypoint"] == rec.solves * SOLVE_S
        # the busy slot: all of its work is CPU time, and wall time too
        assert rec.cpu["timing"] == rec.times["timing"] == BURN_S
        # the waiting slot: the wait is wall time only
        assert rec.cpu["horizon"] == 0.0 and rec.times["horizon"] == SLEEP_S
        assert rec.cpu["total"] == rec.cpu["waypoint"] + BURN_S
        assert rec.times["total"] == rec.cpu["total"] + SLEEP_S


def _wrap(before: Callable[[], None], method: Callable[..., Any]) -> Callable[..., Any]:
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        before()
        return method(*args, **kwargs)

    return wrapped


def test_rekep_records_cpu_beside_wall_per_stage() -> None:
    if "rekep" not in registry.available("planner"):
        pytest.skip("the rekep baseline is not installed")
    clock = VirtualClock()
    planner = make_planner("rekep", clocks=clock.clocks)
    planner._solve_subgoal = _wrap(lambda: clock.work(BURN_S), planner._solve_subgoal)
    planner._command = _wrap(lambda: clock.wait(SLEEP_S), planner._command)
    records = short_episode(planner)
    assert len(records) >= 2
    planned = [r for r in records if "waypoint" in r.times]
    assert planned and planned[0] is records[0]  # the first step plans
    for rec in records:
        assert {"horizon", "total"} <= set(rec.times) <= STAGES
        assert_clocks(rec)
        assert rec.cpu["horizon"] == 0.0 and rec.times["horizon"] == SLEEP_S
        burnt = BURN_S if rec in planned else 0.0
        assert rec.cpu["total"] == burnt and rec.times["total"] == burnt + SLEEP_S
    for rec in planned:
        assert rec.cpu["waypoint"] == rec.times["waypoint"] == BURN_S
        assert rec.cpu["timing"] == rec.times["timing"] == 0.0


def test_stop_records_both_clocks_of_a_span() -> None:
    clock = VirtualClock()
    clock.work(7 * TICK_S)  # the clocks need not start at 0
    clock.wait(3 * TICK_S)
    rec = CycleRecord(t=0.0, times={}, assign=(), remaining=())
    start = stamp(clock.clocks)
    clock.work(BURN_S)
    rec.stop("timing", start, clock.clocks)
    start = stamp(clock.clocks)
    clock.wait(SLEEP_S)
    rec.stop("horizon", start, clock.clocks)
    assert rec.cpu["timing"] == rec.times["timing"] == BURN_S
    assert rec.cpu["horizon"] == 0.0 and rec.times["horizon"] == SLEEP_S
    # a record built without CPU times (a third-party planner) has none
    assert CycleRecord(t=0.0, times={"total": 1.0}, assign=(), remaining=()).cpu == {}


def test_the_default_clocks_are_the_systems() -> None:
    """``stamp()`` and ``stop(stage, start)`` as a third-party planner calls them."""
    assert SYSTEM_CLOCKS.wall is time.perf_counter and SYSTEM_CLOCKS.cpu is time.thread_time
    rec = CycleRecord(t=0.0, times={}, assign=(), remaining=())
    start = stamp()
    burn(1e-3)
    rec.stop("timing", start)
    # cannot fail on any machine: the span's CPU readings enclose burn's own, which
    # differ by at least 1 ms (one clock, monotonic; rounded subtraction is monotonic too)
    assert rec.cpu["timing"] >= 1e-3
    assert set(rec.times) == set(rec.cpu) == {"timing"}


def synthetic_records(seed: int = 3, n: int = 57) -> list[CycleRecord]:
    """Cycles with known times: some without a horizon, the last one untimed (done)."""
    rng = np.random.default_rng(seed)
    records = []
    for i in range(n):
        slots = ("waypoint", "timing") if i % 7 == 3 else ("waypoint", "timing", "horizon")
        wall = {s: float(rng.uniform(1e-4, 2e-2)) for s in slots}
        cpu = {s: wall[s] * float(rng.uniform(0.1, 1.0)) for s in slots}
        wall["total"] = sum(wall.values()) + float(rng.uniform(0, 1e-3))
        cpu["total"] = sum(cpu.values()) + float(rng.uniform(0, 1e-4))
        records.append(
            CycleRecord(t=0.05 * i, times=wall, assign=(0, 1), remaining=("a",), cpu=cpu)
        )
    records.append(CycleRecord(t=0.05 * n, times={}, assign=(0, 1), remaining=()))
    return records


def test_summary_percentiles_are_numpys_over_the_records() -> None:
    records = synthetic_records()
    m = summarize(records, [])
    wall = np.array([r.times.get("total", 0.0) for r in records])
    cpu = np.array([r.cpu.get("total", 0.0) for r in records])
    assert wall[-1] == cpu[-1] == 0.0  # the untimed last cycle counts as 0 s on both clocks
    assert m["cycles"] == len(records)
    assert m["avg_cycle_s"] == pytest.approx(wall.mean(), rel=1e-12)
    assert m["max_cycle_s"] == wall.max()
    assert m["avg_cycle_cpu_s"] == pytest.approx(cpu.mean(), rel=1e-12)
    assert m["max_cycle_cpu_s"] == cpu.max()
    for p in (50, 95, 99):
        assert m[f"p{p}_cycle_s"] == pytest.approx(np.percentile(wall, p), rel=1e-12)
        assert m[f"p{p}_cycle_cpu_s"] == pytest.approx(np.percentile(cpu, p), rel=1e-12)
    for slot in ("waypoint", "timing", "horizon"):
        xs = np.array([r.times[slot] for r in records if slot in r.times])
        cs = np.array([r.cpu[slot] for r in records if slot in r.cpu])
        assert len(cs) == len(xs) < len(records)
        stats = m["subproblems"][slot]
        assert stats["avg_s"] == pytest.approx(xs.mean()) and stats["max_s"] == xs.max()
        assert stats["avg_cpu_s"] == pytest.approx(cs.mean()) and stats["max_cpu_s"] == cs.max()


def test_summary_of_a_planner_without_cpu_times() -> None:
    records = [
        CycleRecord(t=0.0, times={"total": 0.01, "horizon": 0.004}, assign=(), remaining=()),
        CycleRecord(t=0.1, times={"total": 0.03, "horizon": 0.002}, assign=(), remaining=()),
    ]
    m = summarize(records, [])
    assert m["avg_cycle_s"] == pytest.approx(0.02) and m["max_cycle_s"] == 0.03
    assert m["p50_cycle_s"] == pytest.approx(0.02)
    for key in ("avg", "p50", "p95", "p99", "max"):
        assert m[f"{key}_cycle_cpu_s"] is None  # not measured, not 0
    assert m["subproblems"]["horizon"] == {
        "avg_s": pytest.approx(0.003),
        "max_s": 0.004,
        "avg_cpu_s": None,
        "max_cpu_s": None,
    }


def test_cycles_csv_appends_the_cpu_columns(tmp_path: Path) -> None:
    records = synthetic_records(n=9)
    records.append(CycleRecord(t=9.0, times={"total": 0.5}, assign=(1, 0), remaining=("a",)))
    write_outputs(tmp_path, summarize(records, []), records, [])
    with (tmp_path / "cycles.csv").open(newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    assert tuple(reader.fieldnames or ()) == CSV_FIELDS
    assert CSV_FIELDS[: len(OLD_CSV_FIELDS)] == OLD_CSV_FIELDS  # older readers keep working
    assert CSV_FIELDS[len(OLD_CSV_FIELDS) :] == (
        "total_cpu_s",
        "waypoint_cpu_s",
        "timing_cpu_s",
        "horizon_cpu_s",
    )
    for row, rec in zip(rows, records, strict=True):
        for stage in ("waypoint", "timing", "horizon"):
            cell = row[f"{stage}_cpu_s"]
            assert (float(cell) if cell else None) == rec.cpu.get(stage)
            cell = row[f"{stage}_s"]
            assert (float(cell) if cell else None) == rec.times.get(stage)
    assert [float(r["total_cpu_s"]) for r in rows[:-2]] == [r.cpu["total"] for r in records[:-2]]
    assert rows[-2]["total_s"] == rows[-2]["total_cpu_s"] == "0.0"  # the untimed cycle
    assert rows[-1]["total_cpu_s"] == ""  # a cycle timed on the wall clock only
    # the report's reader of the file sees the wall times
    assert cycle_times(tmp_path).tolist() == [r.times.get("total", 0.0) for r in records]

"""CPU-time accounting: each cycle's wall and thread CPU time, per stage, and their statistics.

The oracles are what the clocks must show, not how fast anything runs: a stage that burns a
known amount of the thread's CPU time records at least that much of it; a stage that sleeps
records the sleep as wall time and not as CPU time; wall time is never below CPU time.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from goc_framework import load_task, registry
from goc_framework.experiments.bench import make_planner
from goc_framework.experiments.episode import run_episode
from goc_framework.experiments.metrics import CSV_FIELDS, summarize, write_outputs
from goc_framework.experiments.plots import cycle_times
from goc_framework.interfaces.planner import CycleRecord, stamp
from goc_framework.perception.sources import GroundTruth
from goc_framework.planning.slots import HorizonSolver, TimingSolver

BURN_S = 0.02
"""CPU time the busy stage burns per call [s]."""
SLEEP_S = 0.03
"""Wall time the sleeping stage sleeps per call [s]."""
CLOCK_SLACK_S = 1e-6
"""What two readings of different clocks may disagree by [s]."""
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
    """Busy-loop until this thread's CPU time has advanced by ``cpu_s`` [s]."""
    end = time.thread_time() + cpu_s
    n = 0
    while time.thread_time() < end:
        n += 1


class BurningTiming(TimingSolver):
    """A timing backend that burns :data:`BURN_S` of CPU before solving."""

    def __init__(self, inner: TimingSolver) -> None:
        self.inner = inner

    def solve(self, problem: Any) -> Any:
        burn(BURN_S)
        return self.inner.solve(problem)


class SleepingHorizon(HorizonSolver):
    """A horizon backend that sleeps :data:`SLEEP_S` before solving."""

    def __init__(self, inner: HorizonSolver) -> None:
        self.inner = inner

    def solve(self, problem: Any) -> Any:
        time.sleep(SLEEP_S)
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
        assert 0.0 <= cpu <= rec.times[key] + CLOCK_SLACK_S, key
    stages = [rec.cpu[k] for k in ("waypoint", "timing", "horizon") if k in rec.cpu]
    assert sum(stages) <= rec.cpu["total"] + CLOCK_SLACK_S  # disjoint spans inside the total


def test_goc_mpc_records_cpu_beside_wall_per_slot() -> None:
    planner = registry.create(
        "planner",
        "goc_mpc",
        waypoint_solver=registry.create("waypoint", "sqp"),
        timing_solver=BurningTiming(registry.create("timing", "varpro")),
        horizon_solver=SleepingHorizon(registry.create("horizon", "piqp")),
    )
    records = short_episode(planner)
    assert len(records) >= 2
    for rec in records:
        assert set(rec.times) == STAGES
        assert_clocks(rec)
        assert rec.cpu["timing"] >= BURN_S  # the busy slot: all of the burn is CPU time
        # the sleeping slot: the sleep is wall time only
        assert rec.times["horizon"] - rec.cpu["horizon"] >= SLEEP_S - CLOCK_SLACK_S
        assert rec.cpu["horizon"] < rec.cpu["timing"]
        assert rec.cpu["total"] >= rec.cpu["timing"] + rec.cpu["horizon"]
        assert rec.times["total"] - rec.cpu["total"] >= SLEEP_S - CLOCK_SLACK_S


def _wrap(before: Callable[[], None], method: Callable[..., Any]) -> Callable[..., Any]:
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        before()
        return method(*args, **kwargs)

    return wrapped


def test_rekep_records_cpu_beside_wall_per_stage() -> None:
    if "rekep" not in registry.available("planner"):
        pytest.skip("the rekep baseline is not installed")
    planner = make_planner("rekep")
    planner._solve_subgoal = _wrap(lambda: burn(BURN_S), planner._solve_subgoal)
    planner._command = _wrap(lambda: time.sleep(SLEEP_S), planner._command)
    records = short_episode(planner)
    assert len(records) >= 2
    planned = [r for r in records if "waypoint" in r.times]
    assert planned and planned[0] is records[0]  # the first step plans
    for rec in records:
        assert {"horizon", "total"} <= set(rec.times) <= STAGES
        assert_clocks(rec)
        assert rec.times["horizon"] - rec.cpu["horizon"] >= SLEEP_S - CLOCK_SLACK_S
    for rec in planned:
        assert rec.cpu["waypoint"] >= BURN_S
        assert rec.cpu["horizon"] < rec.cpu["waypoint"]


def test_stop_records_both_clocks_of_a_span() -> None:
    rec = CycleRecord(t=0.0, times={}, assign=(), remaining=())
    start = stamp()
    burn(BURN_S)
    rec.stop("timing", start)
    start = stamp()
    time.sleep(SLEEP_S)
    rec.stop("horizon", start)
    assert rec.cpu["timing"] >= BURN_S and rec.times["timing"] >= rec.cpu["timing"]
    assert rec.times["horizon"] >= SLEEP_S
    assert rec.times["horizon"] - rec.cpu["horizon"] >= SLEEP_S - CLOCK_SLACK_S
    # a record built without CPU times (a third-party planner) has none
    assert CycleRecord(t=0.0, times={"total": 1.0}, assign=(), remaining=()).cpu == {}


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

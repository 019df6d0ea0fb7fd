"""`goc bench` runs its scenarios and writes the documented JSON (no timings asserted)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from goc_framework.errors import ConfigError
from goc_framework.experiments import bench
from goc_framework.experiments.bench import CYCLE_KEYS, SCENARIOS, UNIT_SCENARIO, select
from goc_framework.experiments.metrics import cycle_stats

FIELDS = {
    "name",
    "objects",
    "agents",
    "planner",
    "success",
    "avg_cycle_s",
    "median_cycle_s",
    "p95_cycle_s",
    "max_cycle_s",
    "subproblems",
    "baseline_ratio",
}
"""The fields of a scenario before CPU accounting (kept)."""
CPU_FIELDS = {  # and the planner reset's times
    "p50_cycle_s",
    "p99_cycle_s",
    "avg_cycle_cpu_s",
    "p50_cycle_cpu_s",
    "p95_cycle_cpu_s",
    "p99_cycle_cpu_s",
    "max_cycle_cpu_s",
    "subproblems_cpu",
    "baseline_cpu_ratio",
    "max_reset_s",
    "max_reset_cpu_s",
    "first_command_s",
    "first_command_cpu_s",
    "budget_s",
    "max_cycle_cpu_over_budget",
}


def test_scenarios_cover_the_paper_grid_and_beyond() -> None:
    names = set(SCENARIOS)
    assert {
        "block_stacking_3x2",
        "pick_and_pour",
        "stacking_11x4",
        "stacking_15x4",
        "stacking_20x6",
        "stacking_30x8",
        "stacking_50x10",
        "stacking_100x20",
    } <= names
    assert {f"stacking_{n}x{m}" for n in (5, 8, 11) for m in (2, 3, 4)} <= names
    with pytest.raises(ConfigError, match="unknown scenario 'nope'"):
        select("nope")


@pytest.mark.slow
def test_bench_json(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "goc_framework.cli",
            "bench",
            "--scenarios",
            "block_stacking_3x2",
            "--seeds",
            "1",
            "--out",
            str(out),
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
        env=dict(os.environ),
    )
    assert res.returncode == 0, res.stderr
    assert "| block_stacking_3x2 | 3 | 2 | 1/1 |" in res.stdout
    data = json.loads(out.read_text())
    (row,) = data["scenarios"]
    assert set(row) >= FIELDS
    assert set(row["subproblems"]) == {"waypoint", "timing", "horizon"}
    assert row["success"] == 1.0
    # the ratio is the baseline's average cycle over ours, both in the same file
    assert row["baseline"]["planner"] == "rekep"
    ratio = row["baseline"]["avg_cycle_s"] / row["avg_cycle_s"]
    assert row["baseline_ratio"] == pytest.approx(ratio, rel=1e-12)
    assert row["cycles"] > 0
    assert row["avg_cycle_s"] <= row["max_cycle_s"]
    assert row["baseline"]["avg_cycle_s"] <= row["baseline"]["max_cycle_s"]
    assert data["machine"]["threads"]["OMP_NUM_THREADS"] == "1"
    # CPU accounting: the CPU figures beside the wall ones, u at the top of the file
    assert set(row) >= CPU_FIELDS and set(row["subproblems_cpu"]) == set(row["subproblems"])
    assert next(iter(data)) == "unit_s"
    assert data["unit_s"] == row["p50_cycle_cpu_s"] > 0  # u: this scenario's median CPU cycle
    assert data["unit"]["scenario"] == "block_stacking_3x2"
    assert row["p50_cycle_s"] == row["median_cycle_s"]
    for stat in ("avg", "p50", "p95", "p99", "max"):  # per cycle, CPU time <= wall time
        assert row[f"{stat}_cycle_cpu_s"] <= row[f"{stat}_cycle_s"] + 1e-6
    assert row["baseline"]["avg_cycle_cpu_s"] <= row["baseline"]["max_cycle_cpu_s"]
    cpu_ratio = row["baseline"]["avg_cycle_cpu_s"] / row["avg_cycle_cpu_s"]
    assert row["baseline_cpu_ratio"] == pytest.approx(cpu_ratio, rel=1e-12)
    assert f"u = {1e3 * data['unit_s']:.3f} ms" in res.stdout
    assert "In units of u:" in res.stdout


def fake_row(name: str, scale: float, seeds: int = 1) -> dict:
    """A scenario's row with known figures: every cycle figure ``scale`` times its rank [s]."""
    row = {k: scale * (i + 1) for i, k in enumerate(CYCLE_KEYS)}
    return {
        "name": name,
        "objects": 3,
        "agents": 2,
        "planner": "goc_mpc",
        "success": 1.0,
        "successes": seeds,
        "seeds": seeds,
        "cycles": 10,
        "median_cycle_s": row["p50_cycle_s"],
        **row,
        "subproblems": {"waypoint": scale, "timing": 2 * scale, "horizon": 3 * scale},
        "subproblems_cpu": {"waypoint": scale, "timing": scale, "horizon": scale},
        "baseline_ratio": None,
        "baseline_cpu_ratio": None,
    }


@pytest.fixture
def fake_scenarios(monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, tuple[int, ...]]]:
    """Replace the episodes with :func:`fake_row`; returns the (scenario, seeds) run."""
    calls: list[tuple[str, tuple[int, ...]]] = []

    def run(scenario, seeds, planner_factory=None, on_episode=None) -> dict:
        calls.append((scenario.name, tuple(seeds)))
        scale = 1e-3 if scenario.name == UNIT_SCENARIO else 4e-3
        return fake_row(scenario.name, scale, len(seeds))

    monkeypatch.setattr(bench, "run_scenario", run)
    return calls


def test_bench_measures_u_by_a_short_run_when_not_selected(
    tmp_path: Path, fake_scenarios: list
) -> None:
    out = tmp_path / "bench.json"
    text = bench.bench("pick_and_pour", 3, out, baseline=None)
    # the selected scenario over its seeds, then the unit's scenario on its short run
    assert fake_scenarios == [("pick_and_pour", (0, 1, 2)), (UNIT_SCENARIO, bench.UNIT_SEEDS)]
    data = json.loads(out.read_text())
    assert list(data)[:2] == ["unit_s", "unit"]
    u = fake_row(UNIT_SCENARIO, 1e-3)["p50_cycle_cpu_s"]
    assert data["unit_s"] == u
    assert data["unit"] == {
        "scenario": UNIT_SCENARIO,
        "statistic": "p50_cycle_cpu_s",
        "seeds": len(bench.UNIT_SEEDS),
    }
    assert [r["name"] for r in data["scenarios"]] == ["pick_and_pour"]  # u's run is not a row
    assert text.startswith(f"u = {1e3 * u:.3f} ms: median cycle CPU time of {UNIT_SCENARIO}")
    ms, units = text.split("In units of u:")
    row = data["scenarios"][0]
    ms_cells = next(x for x in ms.splitlines() if x.startswith("| pick_and_pour")).split(" | ")
    u_cells = next(x for x in units.splitlines() if x.startswith("| pick_and_pour")).split(" | ")
    head = next(x for x in ms.splitlines() if x.startswith("| scenario")).split(" | ")
    assert len(ms_cells) == len(u_cells) == len(head)
    for i, key in enumerate(CYCLE_KEYS, start=4):  # after scenario, objects, agents, success
        assert float(ms_cells[i]) == pytest.approx(1e3 * row[key], abs=0.05)
        assert float(u_cells[i]) == pytest.approx(row[key] / u, abs=0.005)
    assert head[4:14] == [
        *(f"{s} ms" for s in ("avg", "p50", "p95", "p99", "max")),
        *(f"CPU {s} ms" for s in ("avg", "p50", "p95", "p99", "max")),
    ]


def test_bench_takes_u_from_the_selected_block_stacking_run(
    tmp_path: Path, fake_scenarios: list
) -> None:
    out = tmp_path / "bench.json"
    bench.bench(f"pick_and_pour,{UNIT_SCENARIO}", 2, out, baseline=None)
    assert fake_scenarios == [("pick_and_pour", (0, 1)), (UNIT_SCENARIO, (0, 1))]  # no extra run
    data = json.loads(out.read_text())
    assert data["unit_s"] == data["scenarios"][1]["p50_cycle_cpu_s"]
    assert data["unit"]["seeds"] == 2


def test_table_in_units_of_a_missing_unit_says_n_a() -> None:
    text = bench.table([fake_row("x", 1e-3)], 0.0)
    cells = text.splitlines()[2].split(" | ")
    assert cells[4:-2] == ["n/a"] * (len(cells) - 6)


def test_cycle_stats_are_the_hand_computed_figures() -> None:
    """21 cycle times 0, 1, ..., 20 s (shuffled): rank ``p / 100 * 20`` is the ``p``-th
    percentile (linear interpolation), so p50 = 10, p95 = 19, p99 = 19.8."""
    xs = np.random.default_rng(0).permutation(np.arange(21.0))
    assert cycle_stats(xs, "s") == pytest.approx(
        {
            "avg_cycle_s": 10.0,
            "p50_cycle_s": 10.0,
            "p95_cycle_s": 19.0,
            "p99_cycle_s": 19.8,
            "max_cycle_s": 20.0,
        },
        rel=1e-12,
    )


def test_first_command_and_budget_ratio_from_the_records(monkeypatch: pytest.MonkeyPatch) -> None:
    """The oracle: figures computed by hand from injected episodes with known times."""
    from types import SimpleNamespace

    def record(wall: float, cpu: float) -> SimpleNamespace:
        return SimpleNamespace(times={"total": wall}, cpu={"total": cpu})

    episodes = iter(
        [  # seed 0: reset 0.5 s CPU, first cycle 0.02 s; seed 1: reset 0.2 s, first 0.1 s
            ((0.6, 0.5), [record(0.03, 0.02), record(0.05, 0.04)]),
            ((0.25, 0.2), [record(0.12, 0.1), record(0.01, 0.01)]),
        ]
    )

    def episode(*args, **kwargs) -> SimpleNamespace:
        (reset, reset_cpu), records = next(episodes)
        metrics = {"success": True, "planner_reset_s": reset, "planner_reset_cpu_s": reset_cpu}
        return SimpleNamespace(metrics=metrics, records=records)

    monkeypatch.setattr(bench, "run_episode", episode)
    planner = SimpleNamespace(name="goc_mpc", options=SimpleNamespace(cycle_budget=0.08))
    row = bench.run_scenario(SCENARIOS["block_stacking_3x2"], [0, 1], lambda: planner)
    assert row["first_command_cpu_s"] == pytest.approx(0.52)  # max(0.5 + 0.02, 0.2 + 0.1)
    assert row["first_command_s"] == pytest.approx(0.63)  # max(0.6 + 0.03, 0.25 + 0.12)
    assert row["budget_s"] == 0.08
    assert row["max_cycle_cpu_over_budget"] == pytest.approx(0.1 / 0.08)
    line = bench.table([row]).splitlines()[2].split(" | ")
    assert line[-4:-2] == ["520.0", "1.25"]
    unbudgeted = SimpleNamespace(name="rekep")
    episodes = iter([((0.1, 0.1), [record(0.01, 0.01)])])
    row = bench.run_scenario(SCENARIOS["block_stacking_3x2"], [0], lambda: unbudgeted)
    assert row["budget_s"] is None and row["max_cycle_cpu_over_budget"] is None

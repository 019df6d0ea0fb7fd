"""`goc bench` runs its scenarios and writes the documented JSON (no timings asserted)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from goc_framework.errors import ConfigError
from goc_framework.experiments.bench import SCENARIOS, select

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


def test_scenarios_cover_the_paper_grid_and_beyond() -> None:
    names = set(SCENARIOS)
    assert {
        "block_stacking_3x2",
        "pick_and_pour",
        "stacking_11x4",
        "stacking_15x4",
        "stacking_20x6",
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
    assert row["median_cycle_s"] <= row["p95_cycle_s"] <= row["max_cycle_s"]
    assert row["avg_cycle_s"] <= row["max_cycle_s"]
    assert row["baseline"]["avg_cycle_s"] <= row["baseline"]["max_cycle_s"]
    assert data["machine"]["threads"]["OMP_NUM_THREADS"] == "1"

"""`goc report`: aggregation in the paper's layout, with the paper's rows beside ours."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from goc_framework.errors import GocError
from goc_framework.report import aggregate, load_runs, report


def write_run(root: Path, name: str, **metrics) -> None:
    d = root / name
    d.mkdir(parents=True)
    (d / "metrics.json").write_text(json.dumps(metrics))


def fake(root: Path) -> None:
    for i, (ok, mx, avg, length) in enumerate(
        [(True, 0.02, 0.004, 2.0), (False, 0.04, 0.006, 3.0)]
    ):
        write_run(
            root,
            f"goc-{i}",
            task="block_stacking",
            success=ok,
            max_cycle_s=mx,
            avg_cycle_s=avg,
            total_path_length_m=length,
            config={"planner": "goc_mpc", "disturbance": "none"},
        )
    write_run(
        root,
        "rk-0",
        task="block_stacking",
        success=True,
        max_cycle_s=9.0,
        avg_cycle_s=7.0,
        total_path_length_m=5.0,
        config={"planner": "rekep", "disturbance": "none"},
    )
    (root / "broken").mkdir()
    (root / "broken" / "metrics.json").write_text("{not json")


def test_aggregate_means_and_stds(tmp_path: Path) -> None:
    fake(tmp_path)
    rows = {r["planner"]: r for r in aggregate(load_runs(tmp_path))}
    goc = rows["goc_mpc"]
    assert goc["runs"] == 2 and goc["success"] == "1/2"
    assert goc["max_time_mean"] == pytest.approx(0.03) and goc["max_time_std"] == pytest.approx(
        0.01
    )
    assert goc["length_mean"] == pytest.approx(2.5)
    assert goc["avg_time_std"] == pytest.approx(np.std([0.004, 0.006]))
    assert goc["paper_table"] == "table1" and goc["paper_success"] == "10/10"
    assert rows["rekep"]["paper_avg_time"] == "7.11 +- 0.186"


def test_report_writes_md_and_csv(tmp_path: Path) -> None:
    fake(tmp_path)
    text = report(tmp_path)
    assert (tmp_path / "report.md").read_text() == text
    assert "| block_stacking | none | goc_mpc | 1/2 |" in text
    rows = list(csv.DictReader((tmp_path / "report.csv").open()))
    assert {r["planner"] for r in rows} == {"goc_mpc", "rekep"}


def test_missing_or_empty_dir(tmp_path: Path) -> None:
    with pytest.raises(GocError, match="no such directory"):
        load_runs(tmp_path / "nope")
    with pytest.raises(GocError, match=r"no metrics\.json"):
        load_runs(tmp_path)


@pytest.mark.slow
def test_table4_sweep_then_report(tmp_path: Path) -> None:
    goc = [sys.executable, "-m", "goc_framework.cli"]
    sweep = tmp_path / "t4"
    res = subprocess.run(
        [
            *goc,
            "run",
            "-m",
            "+experiment=table4",
            "task=multi_stacking_5x2",
            "seed=0,1",
            f"hydra.sweep.dir={sweep}",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
        env=dict(os.environ),
    )
    assert res.returncode == 0, res.stderr
    res = subprocess.run(
        [*goc, "report", str(sweep)], cwd=tmp_path, capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0, res.stderr
    assert "| multi_stacking_5x2 | none | goc_mpc | 2/2 |" in res.stdout
    assert "table4" in res.stdout and "0.319 +- 0.055" in res.stdout

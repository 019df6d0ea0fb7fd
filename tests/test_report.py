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
from goc_framework.experiments.report import aggregate, load_runs, report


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
    # it says what it wrote, and each of those files is there
    said = res.stderr.strip().splitlines()[-1]
    assert said.startswith("goc report: wrote report.md, report.csv, report.html and ")
    assert said.endswith(f"figure(s) into {sweep}")
    figures = int(said.split(" and ")[1].split()[0])
    assert figures == len(list(sweep.glob("*.png"))) > 0


# --- failed jobs and figures ---------------------------------------------------------------

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def image(path: Path) -> np.ndarray:
    """RGB pixels of a PNG file written by the report (after checking it is one)."""
    from matplotlib.image import imread

    assert path.read_bytes()[:8] == PNG_MAGIC, path
    pixels = imread(path)[..., :3]
    assert pixels.shape[0] > 100 and pixels.shape[1] > 100
    assert pixels.std() > 0.05  # not a blank canvas
    return pixels


def count_color(pixels: np.ndarray, rgb: tuple[int, int, int], tol: float = 0.04) -> int:
    return int((np.abs(pixels - np.asarray(rgb) / 255.0).max(axis=-1) < tol).sum())


def has_color(pixels: np.ndarray, rgb: tuple[int, int, int]) -> bool:
    return count_color(pixels, rgb) > 0


def write_cycles(run_dir: Path, totals_s: list[float]) -> None:
    lines = ["cycle,t,total_s"] + [f"{i},{0.05 * i},{t}" for i, t in enumerate(totals_s)]
    (run_dir / "cycles.csv").write_text("\n".join(lines) + "\n")


def scaling(root: Path) -> None:
    """Table IV cells: 5x2 always succeeds, 8x3 never; one 8x3 job crashed."""
    for n, m, ok in ((5, 2, True), (8, 3, False)):
        for seed in range(2):
            name = f"multi_stacking_{n}x{m}-{seed}"
            write_run(
                root,
                name,
                task=f"multi_stacking_{n}x{m}",
                success=ok,
                status="ok",
                max_cycle_s=0.02,
                avg_cycle_s=0.004 * m,
                total_path_length_m=float(n),
                config={"planner": "goc_mpc", "disturbance": "none"},
            )
            write_cycles(root / name, [0.003, 0.004 * m, 0.02])
    write_run(
        root,
        "multi_stacking_8x3-2",
        task="multi_stacking_8x3",
        success=False,
        status="error",
        error="boom",
        config={"planner": "goc_mpc", "disturbance": "none"},
    )


def test_failed_jobs_count_as_failures_outside_the_statistics(tmp_path: Path) -> None:
    scaling(tmp_path)
    rows = {r["task"]: r for r in aggregate(load_runs(tmp_path))}
    bad = rows["multi_stacking_8x3"]
    assert bad["runs"] == 3 and bad["errors"] == 1
    assert bad["success"] == "0/3 (1 failed to run)"
    assert bad["avg_time_mean"] == pytest.approx(0.012)  # the crashed job has no times
    assert (
        rows["multi_stacking_5x2"]["success"] == "2/2" and rows["multi_stacking_5x2"]["errors"] == 0
    )


def test_report_draws_distributions_and_scalability_grid(tmp_path: Path) -> None:
    scaling(tmp_path)
    text = report(tmp_path)
    for name in ("cycle_times", "path_lengths", "scalability"):
        assert f"![{name}]({name}.png)" in text
        image(tmp_path / f"{name}.png")
    grid = image(tmp_path / "scalability.png")
    # success rate 100 % (5x2) is drawn dark green and 0 % (8x3) dark red in RdYlGn
    assert has_color(grid, (0, 104, 55)) and has_color(grid, (165, 0, 38))
    assert not (tmp_path / "graph_").exists() and not list(tmp_path.glob("graph_*.png"))


def test_report_without_scaling_tasks_has_no_grid(tmp_path: Path) -> None:
    fake(tmp_path)
    for name in ("goc-0", "goc-1", "rk-0"):
        write_cycles(tmp_path / name, [0.002, 0.003, 0.01])
    text = report(tmp_path)
    assert not (tmp_path / "scalability.png").exists() and "scalability" not in text
    image(tmp_path / "cycle_times.png")


@pytest.fixture(scope="module")
def short_run(tmp_path_factory) -> Path:
    """A real block-stacking run cut off after 3 s: some nodes complete, some not."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from goc_framework.cli import CONF_DIR
    from goc_framework.cli.hydra_configs import register_plugin_configs
    from goc_framework.experiments.run import run_from_config

    out = tmp_path_factory.mktemp("sweep") / "goc_mpc-0"
    register_plugin_configs([CONF_DIR])
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose("config", overrides=["task=block_stacking", "env=kinematic", "max_time=3"])
    GlobalHydra.instance().clear()
    run_from_config(cfg, out_dir=out)
    return out


def test_run_saves_its_graph_and_final_state(short_run: Path) -> None:
    graph = json.loads((short_run / "graph.json").read_text())
    assert [n["id"] for n in graph["nodes"]][:2] == ["grasp_red", "grasp_green"]
    assert {e["source"] for e in graph["edges"]} <= {n["id"] for n in graph["nodes"]}
    rows = list(csv.DictReader((short_run / "cycles.csv").open()))
    final = graph["final"]
    assert final["cycle"] == len(rows) - 1
    assert final["remaining"] == rows[-1]["remaining"].split()
    assert 0 < len(final["remaining"]) < len(graph["nodes"])  # cut off midway
    assert metrics_of(short_run)["status"] == "ok"


def metrics_of(run_dir: Path) -> dict:
    return json.loads((run_dir / "metrics.json").read_text())


def test_graph_picture_colours_nodes_by_agent(short_run: Path, tmp_path: Path) -> None:
    from goc_framework.cli import main

    out = tmp_path / "g.png"
    assert main(["graph", str(short_run), "--out", str(out)]) == 0
    pixels = image(out)
    blue, orange = (31, 119, 180), (255, 127, 14)  # tab10: the two agents
    assert main(["graph", str(short_run), "--cycle", "0", "--out", str(tmp_path / "c0.png")]) == 0
    start = image(tmp_path / "c0.png")
    # complete nodes are filled at full strength: at the end, both agents have some; at
    # cycle 0 none is complete and only the legend's markers have those colours
    for rgb in (blue, orange):
        assert count_color(pixels, rgb) > 3 * count_color(start, rgb) > 0
    assert main(["graph", str(short_run), "--cycle", "100000"]) == 2  # no such cycle


def test_report_draws_a_representative_graph(short_run: Path) -> None:
    text = report(short_run.parent)
    assert "![graph_goc_mpc-0](graph_goc_mpc-0.png)" in text
    image(short_run.parent / "graph_goc_mpc-0.png")


# --- CPU times -----------------------------------------------------------------------------


def timed(max_s: float, avg_s: float, cpu_share: float) -> dict:
    """The cycle figures of a run since CPU accounting: CPU time ``cpu_share`` of wall."""
    wall = {"avg": avg_s, "p50": 0.8 * avg_s, "p95": 0.5 * max_s, "p99": 0.9 * max_s}
    figures = {f"{k}_cycle_s": v for k, v in wall.items()} | {"max_cycle_s": max_s}
    cpu = {f"{k}_cycle_cpu_s": cpu_share * v for k, v in wall.items()}
    return figures | cpu | {"max_cycle_cpu_s": cpu_share * max_s}


def cpu_runs(root: Path) -> None:
    """block_stacking: two runs with CPU times, one older without; pick_and_pour: older only."""
    common = {"success": True, "total_path_length_m": 2.0}
    cfg = {"config": {"planner": "goc_mpc", "disturbance": "none"}}
    write_run(root, "new-0", task="block_stacking", **common, **cfg, **timed(0.02, 0.004, 0.5))
    write_run(root, "new-1", task="block_stacking", **common, **cfg, **timed(0.04, 0.006, 0.25))
    old = {"max_cycle_s": 0.03, "avg_cycle_s": 0.005}
    write_run(root, "old-0", task="block_stacking", **common, **cfg, **old)
    write_run(root, "old-1", task="pick_and_pour", **common, **cfg, **old)
    write_run(  # a CPU figure that is not a number is left out; the run is still reported
        root, "odd-0", task="pick_and_pour", **common, **cfg, **old, max_cycle_cpu_s="fast"
    )


def test_report_shows_cpu_beside_wall_and_copes_with_older_runs(tmp_path: Path) -> None:
    cpu_runs(tmp_path)
    rows = {r["task"]: r for r in aggregate(load_runs(tmp_path))}
    new, old = rows["block_stacking"], rows["pick_and_pour"]
    # the wall figures of every run, the CPU ones of the runs that have them
    assert new["runs"] == 3 and new["cpu_runs"] == 2 and old["runs"] == 2 and old["cpu_runs"] == 0
    assert new["max_time_mean"] == pytest.approx(0.03)
    assert new["max_cpu_mean"] == pytest.approx(np.mean([0.01, 0.01]))
    assert new["avg_cpu_mean"] == pytest.approx(np.mean([0.002, 0.0015]))
    assert new["avg_cpu_std"] == pytest.approx(np.std([0.002, 0.0015]))
    assert new["p99_time_mean"] == pytest.approx(np.mean([0.018, 0.036]))
    assert new["p99_cpu_mean"] == pytest.approx(np.mean([0.009, 0.009]))
    assert new["p50_cpu_std"] == pytest.approx(np.std([0.0016, 0.0012]))
    assert all(np.isnan(old[f"{k}_mean"]) for k in ("max_cpu", "avg_cpu", "p99_time", "p50_cpu"))
    text = report(tmp_path)
    assert "Max Time (s) | Avg. Time (s) | Max CPU (s) | Avg. CPU (s) | Total Length (m)" in text
    line = next(x for x in text.splitlines() if x.startswith("| block_stacking | none"))
    cells = line.split(" | ")
    assert cells[4:8] == ["0.03 +- 0.00816", "0.005 +- 0.000816", "0.01 +- 0", "0.00175 +- 0.00025"]
    line = next(x for x in text.splitlines() if x.startswith("| pick_and_pour | none"))
    assert line.split(" | ")[6:8] == ["-", "-"]  # older runs: no CPU times
    section = text[text.index("## Cycle times") :]
    line = next(x for x in section.splitlines() if x.startswith("| block_stacking"))
    cells = line.strip("| ").split(" | ")
    assert cells[3:6] == ["live", "3", "2"]
    assert cells[6:] == [
        _pm_text([0.0032, 0.0048]),
        _pm_text([0.01, 0.02]),
        _pm_text([0.018, 0.036]),
        "0.03 +- 0.00816",
        _pm_text([0.0016, 0.0012]),
        _pm_text([0.005, 0.005]),
        _pm_text([0.009, 0.009]),
        "0.01 +- 0",
    ]
    line = next(x for x in section.splitlines() if x.startswith("| pick_and_pour"))
    assert line.strip("| ").split(" | ")[6:] == ["-", "-", "-", "0.03 +- 0", "-", "-", "-", "-"]
    csv_rows = {r["task"]: r for r in csv.DictReader((tmp_path / "report.csv").open())}
    assert float(csv_rows["block_stacking"]["avg_cpu_mean"]) == pytest.approx(0.00175)
    assert csv_rows["pick_and_pour"]["cpu_runs"] == "0"


def _pm_text(values: list[float]) -> str:
    return f"{np.mean(values):.3g} +- {np.std(values):.3g}"

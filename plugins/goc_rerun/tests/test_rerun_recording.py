"""``viz=rerun``: the recording of a kinematic run, read back with Rerun's API, against the
run's own ``cycles.csv`` and ``events.json`` (written by code that knows nothing of Rerun)."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from rrd_read import Recording, run_outputs

from goc_framework.cli import CONF_DIR
from goc_framework.cli.hydra_configs import register_plugin_configs
from goc_framework.errors import ConfigError, GocError, PluginError
from goc_framework.experiments.run import run_from_config
from goc_framework.experiments.viz import build_visualizer
from goc_framework.model.task_file import load_task


def config(*overrides: str):
    register_plugin_configs([CONF_DIR])
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        return compose("config", overrides=list(overrides))


@pytest.fixture(scope="module")
def knocked(tmp_path_factory) -> tuple[Path, Recording]:
    """Block stacking, kinematic world, with a knock-out (progress, backtrack, reassign)."""
    out = tmp_path_factory.mktemp("knock_out")
    cfg = config(
        "task=block_stacking", "env=kinematic", "seed=0", "disturbance=knock_out", "viz=rerun"
    )
    result = run_from_config(cfg, out)
    assert result.metrics["success"], result.metrics["reason"]
    return out, Recording(out / "run.rrd")


def test_one_row_per_cycle_of_the_scene_the_estimates_and_the_plan(knocked) -> None:
    out, rec = knocked
    cycles, _ = run_outputs(out)
    n = len(cycles)
    assert n > 50
    per_cycle = ["/world/grippers", "/world/bodies", "/world/keypoints", "/planner/keypoints"]
    per_cycle += [f"/plan/{a}/{p}" for a in ("left", "right") for p in ("horizon", "spline")]
    for entity in per_cycle:
        assert rec.rows[entity] == n, entity
        assert rec.column(entity, "cycle") == list(range(n)), entity
    times = [float(c["t"]) for c in cycles]
    assert rec.seconds("/plan/left/horizon") == pytest.approx(times)
    # one horizon per cycle: the start plus H = 10 samples of the command
    strips = rec.column("/plan/left/horizon", "LineStrips3D:strips")
    assert {len(s[0]) for s in strips} == {11}
    assert "/world/table" in rec.paths and "/task" in rec.paths


def test_every_event_is_a_text_log_at_its_time_naming_what_happened(knocked) -> None:
    out, rec = knocked
    _, events = run_outputs(out)
    texts = [t[0] for t in rec.column("/events", "TextLog:text")]
    order = sorted(range(len(texts)), key=lambda i: rec.seconds("/events")[i])
    assert len(texts) == len(events)
    assert sorted(rec.seconds("/events")) == pytest.approx(sorted(e["t"] for e in events))
    kinds = [texts[i].split(":")[0] for i in order]
    assert sorted(kinds) == sorted(e["type"] for e in events)
    back = next(e for e in events if e["type"] == "backtrack")
    line = next(t for t in texts if t.startswith("backtrack"))
    assert back["edge"] in line and f"{back['violation']:.4g}" in line and back["node"] in line
    for e in (e for e in events if e["type"] == "progress"):
        assert any(t.startswith(f"progress: {e['node']} ") for t in texts), e
    levels = {t: lv[0] for t, lv in zip(texts, rec.column("/events", "TextLog:level"), strict=True)}
    assert levels[line] == "WARN"


def test_keypoints_of_every_object_and_their_errors_under_ground_truth(knocked) -> None:
    _, rec = knocked
    task = load_task("block_stacking")
    objects = {s.object for s in task.keypoints.values() if s.object}
    assert objects == {"red", "green", "blue"}
    for labels in rec.column("/planner/keypoints", "Points3D:labels"):
        assert {label.split()[0] for label in labels} == set(task.keypoints)
        assert all(" age=" in label and " conf=" in label for label in labels)
    for labels in rec.column("/world/bodies", "Boxes3D:labels"):
        assert set(labels) == objects
    for k in task.keypoints:  # ground truth: every estimate is the truth
        assert max(rec.scalars(f"/perception/error/{k}")) == 0.0
        assert set(rec.scalars(f"/perception/age/{k}")) == {0.0}
    # the bodies are drawn at the true keypoints of their centres
    truth = rec.column("/world/keypoints", "Points3D:positions")
    names = rec.column("/world/keypoints", "Points3D:labels")
    boxes = rec.column("/world/bodies", "Boxes3D:centers")
    for pts, labels, centres in zip(truth, names, boxes, strict=True):
        at = dict(zip(labels, pts, strict=True))
        assert np.allclose(np.asarray(centres), [at[o] for o in ("red", "green", "blue")])


def test_series_equal_the_runs_cycle_table(knocked) -> None:
    out, rec = knocked
    cycles, _ = run_outputs(out)
    assert rec.scalars("/timing/wall/total") == pytest.approx([float(c["total_s"]) for c in cycles])
    assert rec.scalars("/timing/cpu/total") == pytest.approx(
        [float(c["total_cpu_s"]) for c in cycles]
    )
    assert rec.scalars("/graph/remaining") == [float(c["n_remaining"]) for c in cycles]
    states = rec.column("/graph/state", "TextDocument:text")
    changes = 1 + sum(
        (a["remaining"], a["assignment"]) != (b["remaining"], b["assignment"])
        for a, b in itertools.pairwise(cycles)
    )
    assert len(states) == changes
    assert "**remaining** (6)" in states[0][0] and "move_red -> left" in states[0][0]


def test_waypoints_are_the_nodes_of_the_agents_paths(knocked) -> None:
    out, rec = knocked
    cycles, _ = run_outputs(out)
    task = load_task("block_stacking")
    first = rec.column("/plan/left/waypoints", "Points3D:labels")[0]
    remaining = cycles[0]["remaining"].split()
    assert first and set(first) <= set(remaining)
    assert all(
        v in task.nodes
        for labels in rec.column("/plan/right/waypoints", "Points3D:labels")
        for v in labels
    )
    # the spline of the first cycle starts where the gripper is and passes the waypoints
    spline = np.asarray(rec.column("/plan/left/spline", "LineStrips3D:strips")[0][0])
    grip = np.asarray(rec.column("/world/grippers", "Boxes3D:centers")[0][0])
    assert np.linalg.norm(spline[0, :2] - grip[:2]) < 1e-6
    wps = np.asarray(rec.column("/plan/left/waypoints", "Points3D:positions")[0])
    assert min(np.linalg.norm(spline - wps[0], axis=1)) < 0.02


def test_viz_none_writes_no_recording(tmp_path: Path) -> None:
    cfg = config("task=block_stacking", "env=kinematic", "seed=0", "max_time=0.5")
    run_from_config(cfg, tmp_path)
    assert (tmp_path / "metrics.json").exists() and not (tmp_path / "run.rrd").exists()


def test_unknown_visualiser_and_bad_parameter_are_clean_errors(tmp_path: Path) -> None:
    with pytest.raises(PluginError, match=r"viz='nope': no such visualiser; valid: none, rerun"):
        build_visualizer("nope", {}, tmp_path)
    with pytest.raises(ConfigError, match=r"viz\.images_every must be an integer >= 0"):
        build_visualizer("rerun", {"images_every": -1}, tmp_path)
    with pytest.raises(ConfigError, match=r"has no parameter\(s\) colour; valid: images_every"):
        build_visualizer("rerun", {"colour": 1}, tmp_path)
    assert issubclass(PluginError, GocError)


def test_missing_distribution_is_named(tmp_path: Path, monkeypatch) -> None:
    from goc_framework import registry

    monkeypatch.setattr(registry, "available", lambda group: {})
    with pytest.raises(
        PluginError, match=r"provided by the goc-rerun distribution.*plugins/goc_rerun"
    ):
        build_visualizer("rerun", {}, tmp_path)

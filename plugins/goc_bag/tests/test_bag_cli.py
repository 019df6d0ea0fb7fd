"""`goc record`, `goc run perception=replay`, the Table V sweep and its report, end to end."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from test_cli import goc

import goc_framework


def test_the_core_does_not_import_goc_bag() -> None:
    import re

    core = Path(goc_framework.__file__).parent
    pattern = re.compile(r"^\s*(from|import)\s+goc_bag\b", re.MULTILINE)
    offenders = [str(p) for p in core.rglob("*.py") if pattern.search(p.read_text())]
    assert not offenders, "goc record comes through goc_framework.commands, not an import"


def test_record_config_topics_match_the_defaults() -> None:
    import yaml
    from goc_bag.topics import Topics

    pkg = Path(__import__("goc_bag.conf", fromlist=["x"]).__file__).parent
    record = yaml.safe_load((pkg / "goc_record.yaml").read_text())["record"]["topics"]
    replay = yaml.safe_load((pkg / "env" / "replay.yaml").read_text())["replay"]["topics"]
    assert record == Topics().__dict__
    # the replay's keys are every topic, null: the profile's (replay.profile) unless given
    assert replay == dict.fromkeys(Topics().__dict__)
    assert Topics.from_config(replay) == Topics()
    assert (pkg / "experiment" / "table5.yaml").exists()


@pytest.mark.slow
def test_record_then_replay_then_report(tmp_path: Path) -> None:
    bag = tmp_path / "kin.mcap"
    res = goc(
        "record",
        "env=kinematic",
        "task=pick_and_pour",
        "seed=1",
        f"record.path={bag}",
        f"hydra.run.dir={tmp_path / 'live'}",
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    stats = json.loads((tmp_path / "live" / "record.json").read_text())
    assert stats["path"] == str(bag) and stats["bytes"] == bag.stat().st_size
    again = goc("record", "env=kinematic", f"record.path={bag}", cwd=tmp_path)
    assert again.returncode == 2 and f"record.path={bag} exists" in again.stderr
    sweep = tmp_path / "table5"
    res = goc(
        "run",
        "-m",
        "+experiment=table5",
        f"replay.path={bag}",
        f"hydra.sweep.dir={sweep}",
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    (metrics,) = [json.loads(p.read_text()) for p in sweep.rglob("metrics.json")]
    live = json.loads((tmp_path / "live" / "metrics.json").read_text())
    assert metrics["task"] == "pick_and_pour" and metrics["seed"] == 1  # from the bag
    assert (
        metrics["config"]["env"] == "replay" and metrics["perception"]["source"] == "ground_truth"
    )
    assert metrics["success"] == live["success"] and metrics["cycles"] == live["cycles"]
    res = goc("report", str(sweep), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "## Replayed recordings (Table V)" in res.stdout
    row = next(line for line in res.stdout.splitlines() if line.startswith("| pick_and_pour"))
    assert "0.373 +- 0.071" in row and "5/5" in row and "1/1" in row


def test_replay_errors_are_one_line(tmp_path: Path) -> None:
    res = goc("run", "perception=replay", cwd=tmp_path)
    assert res.returncode == 2 and "needs replay.path=FILE.mcap" in res.stderr
    res = goc("run", "perception=replay", "replay.path=missing.mcap", cwd=tmp_path)
    assert res.returncode == 2 and "replay.path=missing.mcap: no such file" in res.stderr
    assert "Traceback" not in res.stderr


@pytest.mark.slow
def test_a_realsense_recording_replays_with_the_overrides_it_names(tmp_path: Path) -> None:
    import shlex

    bag = tmp_path / "rs.mcap"
    res = goc(
        "record",
        "env=kinematic",
        "env.cameras=true",
        "env.camera_size=96",
        "perception=rgbd",
        "perception.segmenter=color",
        "record.profile=realsense",
        "task=block_stacking",
        "seed=0",
        f"record.path={bag}",
        f"hydra.run.dir={tmp_path / 'live'}",
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    stats = json.loads((tmp_path / "live" / "record.json").read_text())
    overrides = [a for o in stats["replay_overrides"] for a in shlex.split(o)]
    assert f"replay.path={bag}" in overrides and "replay.task=block_stacking" in overrides
    # the kinematic world raises no margins: an empty dict, given all the same
    assert "replay.margins={}" in overrides
    res = goc("run", *overrides, f"hydra.run.dir={tmp_path / 'replay'}", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    metrics = json.loads((tmp_path / "replay" / "metrics.json").read_text())
    assert metrics["planner_status"] == "done"
    assert metrics["perception"]["segmenter"] == "color"
    # the round trip says it worked: the graph completed on the estimates is the verdict,
    # and the margins it was given are known margins
    assert metrics["success"] and metrics["world"]["judged_on"] == "graph"
    assert "margins are unknown" not in res.stderr

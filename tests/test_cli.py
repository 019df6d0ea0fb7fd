"""The ``goc`` command line, run as a user runs it."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from goc_framework.model.task_file import builtin_task_dir

GOC = [sys.executable, "-m", "goc_framework.cli"]
METRIC_KEYS = {
    "success",
    "cycles",
    "avg_cycle_s",
    "max_cycle_s",
    "total_path_length_m",
    "makespan_s",
    "backtracks",
    "reassignments",
    "subproblems",
    "reason",
}


def goc(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, HYDRA_FULL_ERROR="0")
    return subprocess.run(
        [*GOC, *args], cwd=cwd, capture_output=True, text=True, env=env, timeout=300
    )


@pytest.mark.slow
def test_run_writes_metrics_and_cycles(tmp_path: Path) -> None:
    out = tmp_path / "run"
    res = goc(
        "run",
        "task=block_stacking",
        "env=kinematic",
        "seed=3",
        f"hydra.run.dir={out}",
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) >= METRIC_KEYS
    assert metrics["success"] is True
    assert set(metrics["subproblems"]) == {"waypoint", "timing", "horizon"}
    assert all({"avg_s", "max_s"} <= set(v) for v in metrics["subproblems"].values())
    rows = list(csv.DictReader((out / "cycles.csv").open()))
    assert len(rows) == metrics["cycles"]
    assert {"t", "total_s", "waypoint_s", "assignment", "remaining", "events"} <= set(rows[0])
    assert str(out) in res.stdout + res.stderr  # says where its outputs are


@pytest.mark.slow
def test_task_path_and_multirun(tmp_path: Path) -> None:
    task = tmp_path / "mine.yaml"
    task.write_text(
        (builtin_task_dir() / "block_stacking.yaml")
        .read_text()
        .replace("name: block_stacking", "name: mine")
    )
    res = goc(
        "run",
        "-m",
        f"task={task}",
        "seed=0,1",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    found = sorted((tmp_path / "sweep").glob("*/metrics.json"))
    assert len(found) == 2
    assert all(json.loads(p.read_text())["task"] == "mine" for p in found)


@pytest.mark.parametrize(
    ("override", "fragment"),
    [
        ("task=no_such_task", "unknown task; valid tasks:"),
        ("solver.waypoint.bogus=1", "has no parameter(s) bogus"),
        ("solver.waypoint.name=nope", "unknown waypoint plugin 'nope'; installed: "),
        ("planner.assignment=magic", "planner.assignment='magic'; valid: exhaustive, model"),
        ("planner.tau_min=-1", "planner.tau_min must be positive"),
    ],
)
def test_bad_input_exits_2_without_traceback(tmp_path: Path, override: str, fragment: str) -> None:
    if override.startswith("solver.waypoint.bogus"):
        override = "+" + override
    res = goc("run", override, f"hydra.run.dir={tmp_path / 'r'}", cwd=tmp_path)
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert fragment in res.stderr
    assert "Traceback" not in res.stderr


def test_bad_task_file_exits_2_naming_file_and_entry(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    text = (
        (builtin_task_dir() / "block_stacking.yaml")
        .read_text()
        .replace("keypoint: red, target: goal", "keypoint: red, target: moon")
    )
    bad.write_text(text)
    res = goc("run", f"task={bad}", f"hydra.run.dir={tmp_path / 'r'}", cwd=tmp_path)
    assert res.returncode == 2
    assert (
        "bad.yaml" in res.stderr
        and "unknown keypoint 'moon'" in res.stderr
        and "place_red" in res.stderr
    )
    assert "Traceback" not in res.stderr


def test_help_and_unknown_command(tmp_path: Path) -> None:
    assert goc("--help", cwd=tmp_path).returncode == 0
    res = goc("fly", cwd=tmp_path)
    assert res.returncode == 2 and "valid: run" in res.stderr


FAKE_COMMANDS = '''\
"""Commands of a fake distribution."""
import sys

from goc_framework.errors import ConfigError


def hello(args):
    """Say hello to the arguments."""
    sys.stdout.write("hello " + " ".join(args) + "\\n")
    return 3


def bad(args):
    """Raise a configuration error."""
    raise ConfigError("bad.setting='x'; valid: y")


NOT_CALLABLE = 42
'''


@pytest.fixture
def fake_plugin(tmp_path: Path) -> dict[str, str]:
    """A distribution on PYTHONPATH registering working, broken and shadowing commands."""
    site = tmp_path / "site"
    info = site / "goc_fake-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: goc-fake\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[goc_framework.commands]\n"
        "hello = goc_fake_commands:hello\n"
        "bad = goc_fake_commands:bad\n"
        "boom = no_such_module_xyz:main\n"
        "inert = goc_fake_commands:NOT_CALLABLE\n"
        "report = goc_fake_commands:hello\n"
    )
    (site / "goc_fake_commands.py").write_text(FAKE_COMMANDS)
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), *sys.path]))


def test_plugin_commands(tmp_path: Path, fake_plugin: dict[str, str]) -> None:
    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [*GOC, *args],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            env=fake_plugin,
            timeout=120,
        )

    text = run("--help").stdout
    plugin_part = text.split("plugin commands")[1]
    assert "hello" in plugin_part and "Say hello to the arguments. (goc-fake 0.1)" in plugin_part
    assert "boom" in plugin_part and "BROKEN" in plugin_part and "record" in plugin_part
    assert "report" not in plugin_part  # a built-in name is not taken over
    res = run("hello", "a", "b")
    assert res.returncode == 3 and res.stdout == "hello a b\n", res.stderr
    res = run("bad")
    assert res.returncode == 2 and "error: bad.setting='x'; valid: y" in res.stderr
    for name, reason in (("boom", "fails to load"), ("inert", "is not callable")):
        res = run(name)
        assert res.returncode == 2, (name, res.stderr)
        assert f"error: goc {name}: command '{name}'" in res.stderr and reason in res.stderr
        assert "goc-fake 0.1" in res.stderr and "Traceback" not in res.stderr
    res = run("fly")
    assert res.returncode == 2
    valid = res.stderr.split("valid: ")[1].strip().split(", ")
    # the built-in commands first, then every plugin command in order of name
    assert valid[:6] == ["run", "plugins", "bench", "report", "graph", "compare"]
    assert valid[6:] == sorted(valid[6:]) and {"bad", "boom", "hello"} <= set(valid[6:])


def test_a_missing_plugin_command_names_its_distribution(monkeypatch, capsys) -> None:
    from goc_framework import cli
    from goc_framework.cli import commands

    monkeypatch.setattr(commands, "plugin_commands", lambda builtin=frozenset(): {})
    assert cli.main(["record", "seed=1"]) == 2
    assert "goc record is provided by the goc-bag distribution" in capsys.readouterr().err
    assert cli.main(["--help"]) == 0
    assert "record            not installed: provided by the goc-bag" in capsys.readouterr().out


def test_a_relative_task_file_is_the_launch_directorys_with_hydra_job_chdir(tmp_path: Path) -> None:
    from goc_framework.model.task_file import builtin_task_dir

    (tmp_path / "mine.yaml").write_text((builtin_task_dir() / "block_stacking.yaml").read_text())
    res = goc(
        "run",
        "task=mine.yaml",
        "env=kinematic",
        "max_time=0.2",
        "hydra.job.chdir=true",
        f"hydra.run.dir={tmp_path / 'out'}",
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["task"] == "block_stacking"


@pytest.mark.parametrize(
    ("make", "said"),
    [
        (lambda p: os.mkfifo(p), "a FIFO (named pipe), not a task file"),
        (lambda p: p.symlink_to("/dev/zero"), "a character device, not a task file"),
        (lambda p: p.symlink_to(p), "a loop of symbolic links, not a task file"),
        (lambda p: p.symlink_to(p.with_name("gone.yaml")), "a symbolic link to nothing"),
    ],
    ids=["fifo", "device", "loop", "dangling"],
)
def test_a_task_path_that_is_no_regular_file_is_named(tmp_path: Path, make, said: str) -> None:
    path = tmp_path / "task.yaml"
    make(path)
    res = goc("run", f"task={path}", "env=kinematic", cwd=tmp_path)
    assert res.returncode == 2 and said in res.stderr and "Traceback" not in res.stderr

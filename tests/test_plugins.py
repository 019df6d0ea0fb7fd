"""The plugin registry, `goc plugins`, Hydra config groups, recording and `goc compare`."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from goc_framework import registry
from goc_framework.cli.hydra_configs import plugin_defaults
from goc_framework.errors import ConfigError, PluginError

ROOT = Path(__file__).resolve().parents[1]
GOC = [sys.executable, "-m", "goc_framework.cli"]
SLOT_GROUPS = (
    "goc_framework.waypoint_solvers",
    "goc_framework.timing_solvers",
    "goc_framework.horizon_solvers",
)


def goc(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*GOC, *args], cwd=cwd, capture_output=True, text=True, timeout=600, env=dict(os.environ)
    )


def test_unknown_plugin_lists_installed() -> None:
    with pytest.raises(PluginError, match=r"unknown horizon plugin 'nope'; installed: .*piqp"):
        registry.load("horizon", "nope")


def test_unknown_parameter_lists_valid_ones() -> None:
    with pytest.raises(ConfigError, match=r"no parameter\(s\) bogus; valid: .*max_iter"):
        registry.create("waypoint", "slsqp", bogus=1)


def test_defaults_come_from_the_constructor() -> None:
    defaults = plugin_defaults(registry.load("env", "kinematic"))
    assert defaults["control_dt"] == 0.05 and defaults["v_max"] == [0.6, 0.6, 0.6, 2.0]
    assert "cutoff" in plugin_defaults(registry.load("planner", "goc_mpc"))


def test_goc_plugins_json(tmp_path: Path) -> None:
    res = goc("plugins", "--json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    table = json.loads(res.stdout)
    assert set(registry.GROUPS.values()) <= set(table)
    for group in SLOT_GROUPS:
        rows = table[group]
        assert len(rows) >= 3, group
        assert all(r["loads"] and r["error"] is None for r in rows), rows
        assert all(r["distribution"] == "goc-solvers" and r["version"] for r in rows)
    assert {r["name"] for r in table["goc_framework.envs"]} >= {"kinematic"}
    commands = {r["name"]: r for r in table["goc_framework.commands"]}
    assert commands["record"]["distribution"] == "goc-bag" and commands["record"]["loads"]
    text = goc("plugins", cwd=tmp_path)
    assert "goc_framework.horizon_solvers:" in text.stdout and "piqp" in text.stdout


def test_constructor_args_overridable_without_plus(tmp_path: Path) -> None:
    out = tmp_path / "r"
    res = goc(
        "run",
        "solver/horizon=clarabel",
        "solver.horizon.max_iter=150",
        "env.control_dt=0.05",
        "planner.sync_gap=0.4",
        "max_time=0.2",
        f"hydra.run.dir={out}",
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    cfg = (out / ".hydra" / "config.yaml").read_text()
    assert "name: clarabel" in cfg and "max_iter: 150" in cfg and "sync_gap: 0.4" in cfg


@pytest.mark.slow
def test_record_and_compare(tmp_path: Path) -> None:
    out = tmp_path / "r"
    res = goc("run", "record_problems=true", f"hydra.run.dir={out}", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    problems = out / "problems.npz"
    assert problems.is_file()
    names = {g: ",".join(sorted(registry.available(g))) for g in ("waypoint", "timing", "horizon")}
    csv_out = tmp_path / "cmp.csv"
    res = goc(
        "compare",
        "--problems",
        str(problems),
        f"solver/waypoint={names['waypoint']}",
        f"solver/timing={names['timing']}",
        f"solver/horizon={names['horizon']}",
        "--out",
        str(csv_out),
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    for slot in ("waypoint", "timing", "horizon"):
        assert f"### {slot}" in res.stdout
    lines = csv_out.read_text().splitlines()
    assert lines[0].startswith("slot,backend,instances,median_ms,p95_ms,max_ms,failures")
    assert len(lines) == 1 + sum(len(n.split(",")) for n in names.values())


def test_compare_bad_input(tmp_path: Path) -> None:
    res = goc(
        "compare", "--problems", str(tmp_path / "none.pkl.gz"), "solver/horizon=piqp", cwd=tmp_path
    )
    assert res.returncode == 2 and "no such problems file" in res.stderr
    junk = tmp_path / "junk.pkl.gz"
    junk.write_bytes(b"not gzip")
    res = goc("compare", "--problems", str(junk), "solver/horizon=piqp", cwd=tmp_path)
    assert res.returncode == 2 and "not a readable problems file" in res.stderr

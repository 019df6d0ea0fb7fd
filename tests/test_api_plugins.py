"""Plugins of other releases, installed for real: one written for 0.1.0, one built for 0.1 only.

``tests/data/plugins/legacy_solver`` is a waypoint solver written from 0.1.0's README (it
imports ``goc_framework.slots``); ``tests/data/plugins/old_release`` declares
``goc-framework>=0.1,<0.2`` and raises if it is ever imported.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from test_third_party_plugin import pip

ROOT = Path(__file__).resolve().parents[1]
PLUGINS = ROOT / "tests" / "data" / "plugins"
GOC = [sys.executable, "-m", "goc_framework.cli"]
MOVED = "moved in goc-framework 0.2.0"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def installed():
    pip("install", "--no-deps", str(PLUGINS / "legacy_solver"), str(PLUGINS / "old_release"))
    yield
    pip("uninstall", "-y", "goc-legacy-solver", "goc-old-release")


def goc(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONWARNINGS": "default::DeprecationWarning"}
    return subprocess.run(
        [*GOC, *args], cwd=cwd, capture_output=True, text=True, timeout=600, env=env
    )


def test_goc_plugins_names_the_incompatible_one_and_why(installed, tmp_path: Path) -> None:
    table = json.loads(goc("plugins", "--json", cwd=tmp_path).stdout)
    row = {r["name"]: r for r in table["goc_framework.timing_solvers"]}["old_timing"]
    assert row["distribution"] == "goc-old-release" and not row["loads"]
    assert row["error"].startswith("PluginError: built for another framework release: ")
    assert "goc-old-release 0.9.0 requires goc-framework" in row["error"]
    assert "<0.2" in row["error"] and "this is goc-framework 0.2.0" in row["error"]
    text = goc("plugins", cwd=tmp_path).stdout
    line = next(ln for ln in text.splitlines() if "old_timing" in ln)
    assert "FAILS: PluginError: built for another framework release" in line
    assert "RuntimeError" not in text, "the incompatible plugin was imported"


def test_selecting_the_incompatible_one_is_one_clear_error(installed, tmp_path: Path) -> None:
    res = goc("run", "solver/timing=old_timing", f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    assert "built for another framework release" in res.stderr
    assert "Traceback" not in res.stderr and "RuntimeError" not in res.stderr


def test_a_0_1_0_solver_stacks_the_blocks_with_one_warning(installed, tmp_path: Path) -> None:
    listed = json.loads(goc("plugins", "--json", cwd=tmp_path).stdout)
    row = {r["name"]: r for r in listed["goc_framework.waypoint_solvers"]}["legacy_slsqp"]
    assert row["loads"] and row["distribution"] == "goc-legacy-solver"
    out = tmp_path / "run"
    res = goc(
        "run",
        "env=kinematic",
        "task=block_stacking",
        "solver/waypoint=legacy_slsqp",
        f"hydra.run.dir={out}",
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["success"], metrics["reason"]
    assert "name: legacy_slsqp" in (out / ".hydra" / "config.yaml").read_text()
    warned = [ln for ln in res.stderr.splitlines() if MOVED in ln]
    assert len(warned) == 1, res.stderr
    assert "goc_framework.slots moved" in warned[0] and "goc_framework.api" in warned[0]
    assert "goc_legacy_solver/solver.py" in warned[0], "the warning names the plugin's line"

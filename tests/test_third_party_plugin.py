"""A separately installed package registers a waypoint solver, a task and its own configs,
and its own tests (the framework's conformance suite, one line) pass against it."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "third_party_plugin"
GOC = [sys.executable, "-m", "goc_framework.cli"]

pytestmark = pytest.mark.slow


def pip(*args: str) -> None:
    subprocess.run(
        [sys.executable, "-m", "pip", "-q", *args], check=True, capture_output=True, timeout=600
    )


@pytest.fixture(scope="module")
def installed():
    pip("install", "--no-deps", str(EXAMPLE))
    yield
    pip("uninstall", "-y", "goc-example-plugin")


def goc(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*GOC, *args], cwd=cwd, capture_output=True, text=True, timeout=600, env=dict(os.environ)
    )


def test_shows_in_goc_plugins(installed, tmp_path: Path) -> None:
    table = json.loads(goc("plugins", "--json", cwd=tmp_path).stdout)
    rows = {r["name"]: r for r in table["goc_framework.waypoint_solvers"]}
    assert rows["auglag"]["distribution"] == "goc-example-plugin" and rows["auglag"]["loads"]
    tasks = {r["name"]: r for r in table["goc_framework.tasks"]}
    assert tasks["example"]["distribution"] == "goc-example-plugin"


def test_selectable_in_a_real_run(installed, tmp_path: Path) -> None:
    out = tmp_path / "run"
    res = goc(
        "run", "solver/waypoint=auglag", "task=two_blocks", f"hydra.run.dir={out}", cwd=tmp_path
    )
    assert res.returncode == 0, res.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["task"] == "two_blocks" and metrics["success"], metrics["reason"]
    cfg = (out / ".hydra" / "config.yaml").read_text()
    assert "name: auglag" in cfg
    assert "rho: 50.0" in cfg, "the package's own YAML config (search path plugin) is used"


def test_its_own_tests_run_the_conformance_suite_and_pass(installed, tmp_path: Path) -> None:
    # the example's tests as its own CI runs them: from outside this checkout's pytest
    # configuration (rootdir, conftest.py, pythonpath), against the installed package
    tests = EXAMPLE / "tests"
    res = subprocess.run(
        [
            sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-c", os.devnull,
            "--rootdir", str(tmp_path), "--confcutdir", str(tests), str(tests),
        ],
        cwd=tmp_path, capture_output=True, text=True, timeout=600, env=dict(os.environ),
    )  # fmt: skip
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
    summary = re.search(r"(\d+) passed", res.stdout)
    assert summary is not None and int(summary.group(1)) > 0, res.stdout[-2000:]
    assert not re.search(r"\d+ (failed|skipped|error)", res.stdout), res.stdout[-2000:]
    assert "TestAugLag::test_known_optimum" in _collected(tests, tmp_path)


def _collected(tests: Path, cwd: Path) -> str:
    """The test ids pytest collects from ``tests`` (as the run above sees them)."""
    res = subprocess.run(
        [
            sys.executable, "-m", "pytest", "-q", "--collect-only", "-p", "no:cacheprovider",
            "-c", os.devnull, "--rootdir", str(cwd), "--confcutdir", str(tests), str(tests),
        ],
        cwd=cwd, capture_output=True, text=True, timeout=600, env=dict(os.environ),
    )  # fmt: skip
    return res.stdout

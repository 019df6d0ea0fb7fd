"""``goc run env=kinematic OVERRIDE``: every bad override exits 2 with one message naming its key.

Most cases run in-process through :func:`goc_framework.cli.main` (fast); a few run the
installed ``goc`` script to check the real exit status. A bad value is refused before the
episode starts, so none of these runs a simulation.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from goc_framework.cli import main

GOC_SCRIPT = Path(sys.executable).parent / "goc"

MIX = "disturbance=mix"
ITEM = "{kind:knock_out,after_node:grasp,delay:0.5}"

BAD = [
    # top-level keys
    (["seed=-1"], "seed must be an integer >= 0, got -1"),
    (["seed=abc"], "seed must be an integer >= 0, got 'abc'"),
    (["seed=1.5"], "seed must be an integer >= 0, got 1.5"),
    (["seed=true"], "seed must be an integer >= 0, got True"),
    (["max_time=abc"], "max_time must be a finite number > 0, got 'abc'"),
    (["max_time=0"], "max_time must be a finite number > 0, got 0"),
    (["max_time=-1"], "max_time must be a finite number > 0, got -1"),
    (["max_time=inf"], "max_time must be a finite number > 0, got inf"),
    (["max_time=nan"], "max_time must be a finite number > 0, got nan"),
    (["task=null"], "task must be a task name or a task YAML file, got None"),
    (["video=maybe"], "video must be true or false, got 'maybe'"),
    (["record_problems=1"], "record_problems must be true or false, got 1"),
    (["skip_finished=abc"], "skip_finished must be true or false, got 'abc'"),
    (["progress=yes"], "progress must be true or false, got 'yes'"),
    # planner options (check_options)
    (["planner.sync_gap=abc"], "planner.sync_gap must be a number, got 'abc'"),
    (["planner.sync_gap=-3"], "planner.sync_gap must be >= 0"),
    (["planner.cutoff=abc"], "planner.cutoff must be a number, got 'abc'"),
    (["planner.horizon_steps=1.5"], "planner.horizon_steps must be an integer, got 1.5"),
    (["planner.return_home=maybe"], "planner.return_home must be true or false, got 'maybe'"),
    (["planner.v_max=[1,2]"], "planner.v_max must be 4 positive numbers"),
    (["planner.assignment=magic"], "planner.assignment='magic'; valid: exhaustive, model"),
    # solver backends' constructor parameters (registry.create names the config key)
    (["solver.waypoint.max_iter=0"], "solver.waypoint.max_iter must be an integer >= 1, got 0"),
    (["solver.waypoint.max_iter=-5"], "solver.waypoint.max_iter must be an integer >= 1, got -5"),
    (["solver.waypoint.max_iter=2.5"], "solver.waypoint.max_iter must be an integer >= 1"),
    (["solver.waypoint.tol=0"], "solver.waypoint.tol must be a finite number > 0, got 0"),
    (["solver.waypoint.qp=nope"], "solver.waypoint.qp='nope'; valid: clarabel, piqp"),
    (["solver.waypoint.stall_exit=maybe"], "solver.waypoint.stall_exit must be true or false"),
    (["solver/waypoint=slsqp", "solver.waypoint.ftol=-1"], "solver.waypoint.ftol must be"),
    (
        ["solver/waypoint=ipopt", "solver.waypoint.print_level=20"],
        "solver.waypoint.print_level must be an integer in [0, 12], got 20",
    ),
    (["solver.timing.max_iter=abc"], "solver.timing.max_iter must be an integer >= 1, got 'abc'"),
    (["solver.timing.feas_tol=nan"], "solver.timing.feas_tol must be a finite number > 0"),
    (
        ["solver/timing=toppra", "solver.timing.grid_per_segment=1"],
        "solver.timing.grid_per_segment must be an integer >= 2, got 1",
    ),
    (["solver.horizon.eps_abs=foo"], "solver.horizon.eps_abs must be a finite number > 0"),
    (["solver.horizon.max_iter=0"], "solver.horizon.max_iter must be an integer >= 1, got 0"),
    (["solver.horizon.verbose=loud"], "solver.horizon.verbose must be true or false"),
    (
        ["solver/horizon=clarabel", "solver.horizon.tol_feas=-1e-8"],
        "solver.horizon.tol_feas must be a finite number > 0",
    ),
    # disturbances
    (["disturbance=knock_out", "disturbance.delay=-5"], "disturbance.delay must be a finite"),
    (["disturbance=knock_out", "disturbance.delay=abc"], "disturbance.delay must be a finite"),
    (
        ["disturbance=knock_out", "disturbance.after_node=nope"],
        "disturbance.after_node='nope' never fires in task 'block_stacking' (it has no such "
        "node); valid: grasp, grasp_blue,",
    ),
    (["disturbance=move_object", "disturbance.at_time=-1"], "disturbance.at_time must be"),
    (["disturbance=move_object", "disturbance.at_time=inf"], "disturbance.at_time must be"),
    (
        [MIX, f"disturbance.items=[{ITEM},{{kind:relocate,after_node:grasp,delay:-5}}]"],
        "disturbance.items[1].delay must be a finite number >= 0, got -5",
    ),
    (
        [MIX, f"disturbance.items=[{ITEM},{{kind:relocate,after_node:nope}}]"],
        "disturbance.items[1].after_node='nope' never fires",
    ),
    # what Hydra cannot compose
    (["env=nope"], "Could not find 'env/nope'"),
    (["planner.nope=1"], "Could not override 'planner.nope'"),
    (["solver/waypoint=nope"], "Could not find 'solver/waypoint/nope'"),
    (["seed=["], "no viable alternative at input '['"),
    (["seed=0,1"], "Ambiguous value for argument 'seed=0,1'"),
]


def _ids(case: object) -> str:
    values = case.values if hasattr(case, "values") else case
    return " ".join(values[0])


@pytest.fixture
def in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Run in ``tmp_path`` (Hydra's default output directories land there)."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _run(args: list[str], out: Path) -> int:
    return main(["run", "env=kinematic", *args, f"hydra.run.dir={out}"])


@pytest.mark.parametrize(("overrides", "message"), BAD, ids=[_ids(c) for c in BAD])
def test_bad_override_exits_2_naming_the_key(
    overrides: list[str], message: str, in_tmp: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status = _run(overrides, in_tmp / "run")
    err = capsys.readouterr().err
    assert status == 2, err
    assert err.count("error: ") == 1 and message in err.split("error: ", 1)[1], err
    assert "Traceback" not in err


def test_a_bad_value_is_bad_input_in_metrics(in_tmp: Path, capsys) -> None:
    assert _run(["seed=-1"], in_tmp / "run") == 2
    capsys.readouterr()
    text = (in_tmp / "run" / "metrics.json").read_text()
    assert "ParameterError: seed must be an integer >= 0, got -1" in text


def test_a_valid_run_still_succeeds(in_tmp: Path, capsys) -> None:
    assert _run(["seed=1.0", "max_time=0.5", "solver.waypoint.max_iter=50.0"], in_tmp / "r") == 0
    assert '"status": "ok"' in (in_tmp / "r" / "metrics.json").read_text()


@pytest.mark.parametrize(
    "overrides",
    [["seed=0,1", "planner.nope=1"], ["seed=0,1", "env=nope"], ["seed=0,1", "seed=["]],
    ids=" ".join,
)
def test_multirun_config_errors_exit_2_before_any_job(
    overrides: list[str], in_tmp: Path, capsys
) -> None:
    sweep = in_tmp / "sweep"
    status = main(["run", "-m", "env=kinematic", *overrides, f"hydra.sweep.dir={sweep}"])
    err = capsys.readouterr().err
    assert status == 2, err
    assert err.startswith("error: ") and "Traceback" not in err
    assert not sweep.exists()


def _goc(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, HYDRA_FULL_ERROR="0")
    return subprocess.run(
        [str(GOC_SCRIPT), *args], cwd=cwd, capture_output=True, text=True, env=env, timeout=300
    )


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("seed=-1", "error: seed must be an integer >= 0, got -1"),
        ("planner.nope=1", "error: Could not override 'planner.nope'"),
        ("solver.waypoint.max_iter=0", "error: solver.waypoint.max_iter must be an integer >= 1"),
    ],
)
def test_goc_script_exit_status(override: str, message: str, tmp_path: Path) -> None:
    if not GOC_SCRIPT.exists():
        pytest.skip(f"no goc script next to {sys.executable}")
    res = _goc("run", "env=kinematic", override, f"hydra.run.dir={tmp_path / 'r'}", cwd=tmp_path)
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert message in res.stderr and "Traceback" not in res.stderr


def test_goc_script_multirun_config_error_exits_2(tmp_path: Path) -> None:
    if not GOC_SCRIPT.exists():
        pytest.skip(f"no goc script next to {sys.executable}")
    sweep = tmp_path / "sweep"
    res = _goc("run", "-m", "seed=0,1", "planner.nope=1", f"hydra.sweep.dir={sweep}", cwd=tmp_path)
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert "error: Could not override 'planner.nope'" in res.stderr
    assert "Traceback" not in res.stderr and not sweep.exists()

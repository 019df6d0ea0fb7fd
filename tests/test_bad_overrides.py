"""``goc run env=kinematic OVERRIDE``: every bad override exits 2 with one message naming its key.

Most cases run in-process through :func:`goc_framework.cli.main` (fast); a few run the
installed ``goc`` script to check the real exit status. A bad value is refused before the
episode starts, so none of these runs a simulation, except the sweeps below whose good
jobs run short episodes.

A sweep (``goc run -m``) with a bad swept value: a value Hydra cannot compose
(``env=kinematic,nope``) is refused before any job runs, naming the job and its
overrides; a value that composes but is bad (``seed=0,abc``) fails only its job, which the
summary lists as bad input with its overrides, the other jobs run and keep their results,
and the sweep exits 2 (1 when a job crashed).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import DictConfig, OmegaConf

from goc_framework.cli import main
from goc_framework.experiments import jobs
from goc_framework.experiments import run as run_module
from goc_framework.experiments.sweep import SweepSummary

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
    # values that compose but do not resolve
    (["seed=${nope}"], "seed=${nope} does not resolve: Interpolation key 'nope' not found"),
    (["seed=???"], "seed is ??? (a mandatory value): give it one"),
    (
        ["planner.sync_gap=${oc.env:GOC_TEST_UNSET_VARIABLE}"],
        "planner.sync_gap=${oc.env:GOC_TEST_UNSET_VARIABLE} does not resolve",
    ),
    (["disturbance=knock_out", "disturbance.delay=${planner.nope}"], "disturbance.delay="),
    # non-finite planner options (the planner's problems refused them mid-episode)
    (["planner.sync_gap=inf"], "planner.sync_gap must be a finite number, got inf"),
    (["planner.tau_max=inf"], "planner.tau_max must be a finite number, got inf"),
    (["planner.v_max=[1,1,1,inf]"], "planner.v_max must be 4 positive numbers (finite)"),
    # GoC-MPC's options that had no range (CycleOptions), a pair out of order, huge counts
    (["planner.v_max=abc"], "planner.v_max must be 4 positive numbers (finite), got 'abc'"),
    (["planner.a_max=[1,2,3,a]"], "planner.a_max must be 4 positive numbers (finite)"),
    (["planner.theta_scale=-1"], "planner.theta_scale must be positive, got -1"),
    (["planner.epsilon=-1"], "planner.epsilon must be >= 0, got -1"),
    (["planner.backtrack_epsilon=inf"], "planner.backtrack_epsilon must be a finite number"),
    (["planner.approach_height=-0.1"], "planner.approach_height must be >= 0, got -0.1"),
    (["planner.balance=abc"], "planner.balance must be a number, got 'abc'; valid: a finite"),
    (["planner.hysteresis=1.5"], "planner.hysteresis must be in [0, 1], got 1.5"),
    (["planner.z_min=inf"], "planner.z_min must be a finite number, got inf"),
    (
        ["planner.max_keypoint_age=-1"],
        "planner.max_keypoint_age must be >= 0 (inf: no limit), got -1",
    ),
    (["planner.grasp_settle=-inf"], "planner.grasp_settle must be >= 0 (inf: no limit)"),
    (
        ["planner.tau_min=50"],
        "planner.tau_min must be <= planner.tau_max, got tau_min=50 and tau_max=30.0",
    ),
    (
        ["planner.horizon_steps=100000000"],
        "planner.horizon_steps must be an integer in [1, 10000], got 100000000",
    ),
    (["planner.solve_top=0"], "planner.solve_top must be an integer in [1, 10000], got 0"),
    # the ReKep baseline's options
    (["planner=rekep", "planner.finite_differences=maybe"], "planner.finite_differences must"),
    (["planner=rekep", "planner.seed=-1"], "planner.seed must be >= 0, got -1"),
    (["planner=rekep", "planner.v_max=abc"], "planner.v_max must be 4 positive numbers"),
    (["planner=rekep", "planner.replan_every=abc"], "planner.replan_every must be an integer"),
    # the kinematic world's parameters (registry.create names the env.* key)
    (["env.control_dt=0"], "env.control_dt must be a finite number > 0, got 0"),
    (["env.v_max=[1,1,-1,1]"], "env.v_max[2] must be a finite number > 0, got -1"),
    (["env.home_height=-1"], "env.home_height must be a finite number > table_height (0)"),
    (["env.cameras=maybe"], "env.cameras must be true, false or null, got 'maybe'"),
    (["env.camera_size=8"], "env.camera_size must be an integer in [16, 2048], got 8"),
    (["env.num_cameras=3"], "env.num_cameras must be 1 or 2 (front, back), got 3"),
    (["env.cloth_substeps=1.5"], "env.cloth_substeps must be an integer in [1, 100], got 1.5"),
    # the degraded perception source
    (["perception=degraded", "perception.noise=abc"], "perception.noise must be a finite number"),
    (["perception=degraded", "perception.noise=inf"], "perception.noise must be a finite number"),
    (["perception=degraded", "perception.latency=true"], "perception.latency must be a finite"),
    (
        ["perception=degraded", "perception.dropout=1.5"],
        "perception.dropout must be a finite number in [0, 1], got 1.5",
    ),
    (["perception=degraded", "perception.seed=-1"], "perception.seed must be an integer >= 0"),
    (
        ["perception=degraded", "perception.source=nope"],
        "perception.source='nope'; valid: ground_truth,",
    ),
    (["perception=degraded", "perception.source=degraded"], "perception.source=degraded would"),
    # disturbances the world does not know, checked once it is built
    (
        ["disturbance=knock_out", "disturbance.kind=nope"],
        "disturbance.kind='nope': env 'kinematic' has no such disturbance; valid: knock_out, mix,",
    ),
    (
        ["disturbance=knock_out", "+disturbance.params.force=3"],
        "disturbance.params: disturbance 'knock_out' of env 'kinematic' has no parameter(s) "
        "force; valid: agent, displacement",
    ),
    (
        [MIX, f"disturbance.items=[{ITEM},{{kind:nope,after_node:grasp}}]"],
        "disturbance.items[1].kind='nope': env 'kinematic' has no such disturbance",
    ),
    # a top-level key only the command line adds
    (["+max_tme=3"], "unknown top-level key(s) 'max_tme' (added with `+`"),
    (["+max_tme=3"], "valid: disturbance, env, max_time, perception, planner,"),
    (["++extra.key=1"], "unknown top-level key(s) 'extra'"),
    # Hydra's mode flags exclude each other (Hydra itself raises a ValueError)
    (["-m", "--cfg", "job"], "-m/--multirun and --cfg cannot be given together; give one of"),
    (["--run", "-m", "seed=0,1"], "--run and -m/--multirun cannot be given together"),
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


def test_a_value_that_does_not_resolve_is_bad_input_in_metrics(in_tmp: Path, capsys) -> None:
    assert _run(["seed=${nope}"], in_tmp / "run") == 2
    capsys.readouterr()
    m = json.loads((in_tmp / "run" / "metrics.json").read_text())
    assert m["status"] == "error" and m["config_error"] is True
    assert m["error"] == "seed=${nope} does not resolve: Interpolation key 'nope' not found"


def test_a_valid_run_still_succeeds(in_tmp: Path, capsys) -> None:
    assert _run(["seed=1.0", "max_time=0.5", "solver.waypoint.max_iter=50.0"], in_tmp / "r") == 0
    assert '"status": "ok"' in (in_tmp / "r" / "metrics.json").read_text()


@pytest.mark.parametrize(
    "overrides",
    [
        [
            *("planner.grasp_settle=inf", "planner.max_keypoint_age=inf", "planner.tau_min=30"),
            *("planner.hysteresis=1", "planner.balance=0", "planner.z_min=-0.5", "++seed=2"),
            *("env.cameras=false", "env.num_cameras=2.0", "env.cloth_substeps=3"),
        ],
        [
            *("perception=degraded", "perception.noise=0.001", "perception.dropout=1"),
            *("perception.seed=3", "disturbance=knock_out", "+disturbance.params.agent=0"),
        ],
    ],
    ids=["edges-of-the-ranges", "degraded-and-knock-out"],
)
def test_valid_values_at_the_edges_of_the_ranges_run(
    overrides: list[str], in_tmp: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status = _run(["max_time=0.3", *overrides], in_tmp / "r")
    assert status == 0, capsys.readouterr().err
    assert '"status": "ok"' in (in_tmp / "r" / "metrics.json").read_text()


def test_added_top_level_keys_are_only_those_the_command_line_put_there() -> None:
    cfg = OmegaConf.create(
        {
            "seed": 2,
            "replay": {"path": None, "perception_params": {"min_pixels": 10}},
            "max_tme": 3,
            "extra": {"a": {"b": 1}},
            "launcher_node": {"n": 1},
        }
    )
    overrides = [
        "++seed=2",  # a key of the framework's config: never added
        "+replay.perception_params.min_pixels=10",  # under a key a config file sets
        "+max_tme=3",
        "+extra.a.b=1",
        "+launcher_node=big",  # a config group's option (its own package)
        "env=kinematic",
    ]
    added = run_module.added_top_level_keys(cfg, overrides, groups=["launcher_node", "env"])
    assert added == ["extra", "max_tme"]
    assert run_module.added_top_level_keys(cfg, ["seed=["]) == []  # Hydra refuses it itself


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


# --- bad values swept in a multirun -----------------------------------------------------------


def _sweep(args: list[str], sweep: Path) -> int:
    return main(["run", "-m", "env=kinematic", "max_time=0.3", *args, f"hydra.sweep.dir={sweep}"])


def _metrics(run_dir: Path) -> dict:
    return json.loads((run_dir / "metrics.json").read_text())


@pytest.mark.parametrize(
    ("swept", "overrides", "message"),
    [
        (
            "seed=0,abc",
            "env=kinematic max_time=0.3 seed=abc",
            "ParameterError: seed must be an integer >= 0, got 'abc'",
        ),
        (
            "planner.sync_gap=0.5,-3",
            "env=kinematic max_time=0.3 planner.sync_gap=-3",
            "planner.sync_gap must be >= 0, got -3",
        ),
        (
            "max_time=0.3,nan",
            "env=kinematic max_time=nan",  # the swept max_time replaces the shared one
            "max_time must be a finite number > 0, got nan",
        ),
        (
            "seed=0,${nope}",
            r"env=kinematic max_time=0.3 seed=$\{nope\}",  # as Hydra writes it back (escaped)
            "seed=${nope} does not resolve: Interpolation key 'nope' not found",
        ),
    ],
    ids=["seed", "sync_gap", "max_time", "interpolation"],
)
def test_a_bad_swept_value_fails_only_its_job_as_bad_input(
    swept: str, overrides: str, message: str, in_tmp: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sweep = in_tmp / "sweep"
    status = _sweep([swept], sweep)
    err = capsys.readouterr().err
    assert status == 2, err  # bad input, not a crash (1)
    assert "Traceback" not in err
    head, line = err.split("error: ", 1)[1].splitlines()[:2]
    assert head.startswith("1 job(s) failed; sweep ") and "1 failed (1 on bad input)" in head
    assert line.startswith("  job 1: ") and message in line, line
    assert f"(bad input; overrides: {overrides};" in line, line
    assert line.endswith(f"{sweep / '1'}/metrics.json)")
    good = _metrics(sweep / "0")  # the other job ran and kept its results
    assert good["status"] == "ok" and good["cycles"] > 0
    failed = _metrics(sweep / "1")
    assert failed["status"] == "error" and failed["config_error"] is True
    assert message.split(": ", 1)[-1] in failed["error"]
    assert [m["status"] for m in jobs.read_marks(sweep)] == ["ok", "config_error"]


def test_a_sweep_with_a_crash_and_bad_input_exits_1_naming_both(
    in_tmp: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    real = run_module.run_from_config

    def crash_on_seed_1(cfg: DictConfig, *args, **kwargs):
        if cfg.seed == 1:
            raise ValueError("oops: a plugin bug")
        return real(cfg, *args, **kwargs)

    monkeypatch.setattr(run_module, "run_from_config", crash_on_seed_1)
    sweep = in_tmp / "sweep"
    assert _sweep(["seed=0,1,abc"], sweep) == 1  # a crash outweighs bad input
    err = capsys.readouterr().err.split("error: ", 1)[1]
    assert (
        "3 jobs: 1 ran, 0 skipped (already finished), 2 failed (1 on bad input, 1 crashed)" in err
    )
    lines = err.splitlines()[1:3]
    assert lines[0].startswith("  job 1: ValueError: oops: a plugin bug (crashed; overrides: ")
    assert lines[1].startswith("  job 2: ParameterError: seed must be an integer >= 0, got 'abc'")
    assert "(bad input; overrides: env=kinematic max_time=0.3 seed=abc;" in lines[1]
    assert _metrics(sweep / "0")["status"] == "ok"
    assert _metrics(sweep / "1")["config_error"] is False
    assert _metrics(sweep / "2")["config_error"] is True


@pytest.mark.parametrize(
    ("swept", "fragments"),
    [
        (
            ["env=kinematic,nope"],
            ["sweep job 1 (env=nope max_time=0.3) cannot be composed (no job ran)", "env/nope"],
        ),
        (
            ["seed=0,1", "planner.nope=1,2"],
            [
                "sweep job 0 (env=kinematic max_time=0.3 seed=0 planner.nope=1) cannot be "
                "composed (no job ran)",
                "Could not override 'planner.nope'",
            ],
        ),
        (
            ["solver/waypoint=sqp,nope"],
            ["sweep job 1 (", "solver/waypoint=nope", "Could not find 'solver/waypoint/nope'"],
        ),
        (
            ["seed=interval(0,1)"],
            [
                "the sweep cannot be expanded (no job ran): seed=interval(0,1): BasicSweeper "
                "does not support sweep type"
            ],
        ),
    ],
    ids=["group-option", "key", "solver", "interval"],
)
def test_a_swept_value_that_does_not_compose_exits_2_before_any_job(
    swept: list[str], fragments: list[str], in_tmp: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sweep = in_tmp / "sweep"
    status = _sweep(swept, sweep)
    err = capsys.readouterr().err
    assert status == 2, err
    assert err.startswith("error: ") and err.count("error: ") == 1 and "Traceback" not in err
    for fragment in fragments:
        assert fragment in err, err
    assert not sweep.exists()  # nothing ran


def test_the_summary_names_each_failed_jobs_overrides(tmp_path: Path) -> None:
    (tmp_path / "1" / ".hydra").mkdir(parents=True)
    (tmp_path / "1" / ".hydra" / "overrides.yaml").write_text("- seed=abc\n- max_time=1\n")
    marks = [
        {"num": 0, "dir": str(tmp_path / "0"), "status": "ok", "error": ""},
        {"num": 1, "dir": str(tmp_path / "1"), "status": "config_error", "error": "E: bad"},
        {"num": 2, "dir": str(tmp_path / "2"), "status": "error", "error": "ValueError: x"},
    ]
    summary = SweepSummary(tmp_path, 3, marks)
    assert summary.describe(marks[1]) == (
        f"job 1: E: bad (bad input; overrides: seed=abc max_time=1; {tmp_path / '1'}/metrics.json)"
    )
    assert summary.describe(marks[2]) == (  # no .hydra/overrides.yaml: left out
        f"job 2: ValueError: x (crashed; {tmp_path / '2'}/metrics.json)"
    )
    assert "2 failed (1 on bad input, 1 crashed)" in summary.text()
    assert summary.exit_code == 1
    assert SweepSummary(tmp_path, 3, marks, output_subdir=None).overrides(marks[1]) is None

"""Sweeps: launchers (joblib, Ray, submitit), failures, skip-finished, progress bars."""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import pickle
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from hydra import compose
from omegaconf import OmegaConf

from goc_framework.experiments import jobs
from goc_framework.experiments.sweep import BASIC_SWEEPER, SweepCallback, SweepSummary, count_jobs

GOC = [sys.executable, "-m", "goc_framework.cli"]
SHORT = ["task=block_stacking", "env=kinematic"]
"""A short kinematic episode: block stacking cut off by a small max_time."""


def goc(*args: str, cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*GOC, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        env=dict(os.environ, HYDRA_FULL_ERROR="0", **(env or {})),
        timeout=300,
    )


def metrics(run_dir: Path) -> dict:
    return json.loads((run_dir / "metrics.json").read_text())


def assert_ran(run_dir: Path) -> dict:
    """The job ran its episode to the end and wrote every output."""
    m = metrics(run_dir)
    assert m["status"] == "ok" and m["cycles"] > 0, m
    assert len((run_dir / "cycles.csv").read_text().splitlines()) == m["cycles"] + 1
    assert json.loads((run_dir / "graph.json").read_text())["task"] == "block_stacking"
    return m


# --- configuration fingerprints, finished jobs, job counts (in-process, fast) -------------


def test_fingerprint_ignores_only_how_a_job_runs(hydra_configs) -> None:
    base = jobs.fingerprint(compose("config", overrides=["seed=1"]))
    same = compose("config", overrides=["seed=1", "progress=true", "skip_finished=false"])
    assert jobs.fingerprint(same) == base
    assert jobs.fingerprint(compose("config", overrides=["seed=2"])) != base
    assert jobs.fingerprint(compose("config", overrides=["seed=1", "planner.sync_gap=0.3"])) != base


def test_finished_needs_status_ok_and_same_config(tmp_path: Path) -> None:
    assert jobs.finished(tmp_path, "abc") == (False, "no metrics.json")
    (tmp_path / "metrics.json").write_text("{trunc")
    assert jobs.finished(tmp_path, "abc") == (False, "metrics.json is unreadable")
    (tmp_path / "metrics.json").write_text(json.dumps({"status": "error", "config_sha256": "abc"}))
    assert jobs.finished(tmp_path, "abc") == (False, "status is 'error'")
    (tmp_path / "metrics.json").write_text(json.dumps({"status": "ok", "config_sha256": "xyz"}))
    assert jobs.finished(tmp_path, "abc") == (False, "its configuration differs")
    (tmp_path / "metrics.json").write_text(json.dumps({"status": "ok", "config_sha256": "abc"}))
    assert jobs.finished(tmp_path, "abc") == (True, "finished")


def test_count_jobs_of_basic_sweeper(hydra_configs) -> None:
    table4 = compose("config", overrides=["+experiment=table4"], return_hydra_config=True)
    assert count_jobs(table4) == (9 + 4) * 5  # the paper's cells and four larger teams
    cfg = OmegaConf.create(
        {
            "hydra": {
                "sweeper": {"_target_": BASIC_SWEEPER, "params": {"seed": "range(0,10)"}},
                "overrides": {"task": ["planner=goc_mpc,rekep", "seed=0,1,2", "max_time=3"]},
            }
        }
    )
    assert count_jobs(cfg) == 2 * 3  # the command line's seed=... replaces the sweeper's
    cfg.hydra.sweeper._target_ = "some.other.Sweeper"
    assert count_jobs(cfg) is None


def test_documented_launcher_configs_compose(hydra_configs) -> None:
    ray = compose(
        "config",
        overrides=["hydra/launcher=ray_cluster", "hydra.launcher.ray.init.address=10.0.0.1:6379"],
        return_hydra_config=True,
    ).hydra.launcher
    assert ray._target_.endswith("RayLauncher") and ray.ray.init.address == "10.0.0.1:6379"
    assert ray.ray.init.object_store_memory is None and ray.ray.remote.num_cpus == 1
    slurm = compose(
        "config",
        overrides=[
            "hydra/launcher=submitit_slurm",
            "hydra.launcher.partition=cpu",
            "hydra.launcher.cpus_per_task=1",
            "hydra.launcher.mem_gb=4",
            "hydra.launcher.timeout_min=60",
        ],
        return_hydra_config=True,
    ).hydra.launcher
    assert slurm._target_.endswith("SlurmLauncher") and slurm.partition == "cpu"
    joblib = compose(
        "config",
        overrides=["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"],
        return_hydra_config=True,
    ).hydra.launcher
    assert joblib.n_jobs == 2


@pytest.mark.parametrize("path", ["/tmp/a b/c", "/tmp/it's", "/tmp/x,y=z", "/tmp/b\\s", "c:\\"])
def test_sweep_dir_override_round_trips(path: str) -> None:
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from goc_framework.experiments.sweep import _quote

    override = OverridesParser.create().parse_override(f"hydra.sweep.dir={_quote(path)}")
    assert override.value() == path


def test_summary_exit_codes(tmp_path: Path) -> None:
    def summary(*statuses: str) -> SweepSummary:
        marks = [{"num": i, "status": s, "dir": "d", "error": ""} for i, s in enumerate(statuses)]
        return SweepSummary(tmp_path, 4, marks)

    assert summary("ok", "skipped", "ok", "ok").exit_code == 0
    assert summary("ok", "config_error", "ok", "ok").exit_code == 2
    assert summary("error", "config_error", "ok", "ok").exit_code == 1
    text = summary("ok", "skipped", "error").text()
    assert "4 jobs: 1 ran, 1 skipped" in text and "1 failed" in text
    assert "1 unaccounted for" in text


def test_callback_pickles_without_its_bar() -> None:
    cb = SweepCallback(poll_s=0.25)
    cb._thread = object()  # stands for a running thread: launchers pickle callbacks to jobs
    copy = pickle.loads(pickle.dumps(cb))
    assert copy.poll_s == 0.25 and copy._thread is None


# --- sweeps through the command line ---------------------------------------------------------

CRASH_PLUGIN = """
from goc_framework.interfaces.perception import Perception


class CrashAfter(Perception):
    \"\"\"Ground truth until world time ``at``, then a plugin bug (ValueError).\"\"\"

    name = "crash"

    def __init__(self, at: float = 2.0) -> None:
        self.at = at

    def observe(self, obs):
        if obs.t >= self.at:
            raise ValueError(f"oops: crashed at t={obs.t:.2f} s")
        obs.keypoint_age = dict.fromkeys(obs.keypoints, 0.0)
        return obs
"""


@pytest.fixture(scope="module")
def crash_env(tmp_path_factory) -> dict[str, str]:
    """An installed third-party perception plugin ``crash`` that raises at ``perception.at``.

    A job crashes (not bad input) the way a buggy plugin makes it crash.
    """
    site = tmp_path_factory.mktemp("crash_site")
    info = site / "goc_crash-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: goc-crash\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[goc_framework.perception]\ncrash = goc_crash_perception:CrashAfter\n"
    )
    (site / "goc_crash_perception.py").write_text(CRASH_PLUGIN)
    return {"PYTHONPATH": os.pathsep.join([str(site), *sys.path])}


@pytest.fixture(scope="module")
def joblib_sweep(
    tmp_path_factory, crash_env: dict[str, str]
) -> tuple[Path, list[str], subprocess.CompletedProcess, dict[str, str]]:
    """Three jobs on 2 joblib workers; the third crashes inside the job (its plugin raises)."""
    root = tmp_path_factory.mktemp("joblib")
    args = [
        "run",
        "-m",
        "hydra/launcher=joblib",
        "hydra.launcher.n_jobs=2",
        *SHORT,
        "perception=crash",
        "max_time=1,1.5,3",
        f"hydra.sweep.dir={root / 'sweep'}",
    ]
    res = goc(*args, "progress=true", cwd=root, env=crash_env)
    return root / "sweep", args, res, crash_env


@pytest.mark.slow
def test_joblib_sweep_records_a_failing_job_and_finishes_the_others(joblib_sweep) -> None:
    sweep, _, res, _ = joblib_sweep
    out = res.stdout + res.stderr
    assert "Joblib.Parallel(n_jobs=2" in out
    assert res.returncode == 1, out  # a job raised: the sweep says so after running all
    assert "1 job(s) failed" in res.stderr and "job 2: ValueError" in res.stderr
    for num, max_time in ((0, 1.0), (1, 1.5)):
        m = assert_ran(sweep / str(num))
        assert m["makespan_s"] == pytest.approx(max_time, abs=0.051)
    failed = metrics(sweep / "2")
    assert failed["success"] is False and failed["status"] == "error"
    assert failed["error_type"] == "ValueError" and "oops" in failed["error"]
    assert failed["config_error"] is False
    assert "Traceback" in failed["traceback"] and "goc_crash_perception.py" in failed["traceback"]
    assert failed["task"] == "block_stacking" and failed["config"]["planner"] == "goc_mpc"
    marks = jobs.read_marks(sweep)
    assert [m["status"] for m in marks] == ["ok", "ok", "error"]
    # progress=true: the launching process shows jobs done out of the sweep's 3
    assert "3/3 jobs" in res.stderr
    assert "s world time" not in res.stderr  # episode bars stay off inside sweeps


@pytest.mark.slow
def test_rerun_skips_finished_jobs_and_retries_failed_ones(joblib_sweep) -> None:
    sweep, args, _, crash_env = joblib_sweep
    before = {n: (sweep / n / "metrics.json").stat().st_mtime_ns for n in "012"}
    res = goc(*args, cwd=sweep.parent, env=crash_env)
    out = res.stdout + res.stderr
    assert res.returncode == 1, out
    after = {n: (sweep / n / "metrics.json").stat().st_mtime_ns for n in "012"}
    assert after["0"] == before["0"] and after["1"] == before["1"]
    assert after["2"] != before["2"]  # the failed job ran again (and failed again)
    for n in "01":
        assert f"skipped {sweep / n}: already finished" in out
    assert f"running {sweep / '2'} again: status is 'error'" in out
    assert "0 ran, 2 skipped (already finished), 1 failed" in out
    assert [m["status"] for m in jobs.read_marks(sweep)] == ["skipped", "skipped", "error"]
    # skip_finished=false runs a finished job again
    res = goc(*args[:4], *SHORT, "max_time=1", "skip_finished=false", args[-1], cwd=sweep.parent)
    assert res.returncode == 0, res.stderr
    assert (sweep / "0" / "metrics.json").stat().st_mtime_ns != before["0"]
    assert_ran(sweep / "0")


@pytest.mark.slow
def test_sweep_with_bad_input_in_one_job_exits_2(tmp_path: Path) -> None:
    """Hydra's basic launcher; task is only looked up inside the job."""
    sweep = tmp_path / "sweep"
    res = goc(
        "run",
        "-m",
        "task=no_such_task,block_stacking",
        "max_time=1",
        f"hydra.sweep.dir={sweep}",
        cwd=tmp_path,
    )
    assert res.returncode == 2, res.stdout + res.stderr
    bad = metrics(sweep / "0")
    assert bad["status"] == "error" and bad["config_error"] is True
    assert "unknown task; valid tasks:" in bad["error"]
    assert "job 0: TaskFileError: no_such_task: unknown task" in res.stderr
    assert_ran(sweep / "1")


@pytest.mark.slow
def test_single_run_records_a_crash_and_exits_nonzero(
    tmp_path: Path, crash_env: dict[str, str]
) -> None:
    out = tmp_path / "run"
    args = ("run", *SHORT, "perception=crash", "perception.at=0.5", f"hydra.run.dir={out}")
    res = goc(*args, cwd=tmp_path, env=crash_env)
    assert res.returncode == 1
    assert "ValueError" in res.stderr
    m = metrics(out)
    assert m["status"] == "error" and m["error_type"] == "ValueError"


@pytest.mark.slow
def test_episode_progress_bar(tmp_path: Path) -> None:
    res = goc(
        "run",
        *SHORT,
        "max_time=1",
        "progress=true",
        f"hydra.run.dir={tmp_path / 'a'}",
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    assert "1.0/1.0 s world time" in res.stderr and "cycles=20" in res.stderr
    res = goc("run", *SHORT, "max_time=1", f"hydra.run.dir={tmp_path / 'b'}", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "world time" not in res.stderr  # stderr is not a terminal: no bar by default


@pytest.mark.slow
def test_submitit_local_sweep(tmp_path: Path) -> None:
    res = goc(
        "run",
        "-m",
        "hydra/launcher=submitit_local",
        "hydra.launcher.timeout_min=5",
        *SHORT,
        "max_time=1",
        "seed=0,1",
        "hydra.sweep.dir=sub",
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    assert "Submitit 'local' sweep output dir" in res.stdout + res.stderr
    sweep = tmp_path / "sub"
    assert (sweep / ".submitit").is_dir()  # the jobs ran as submitit's own processes
    assert [assert_ran(sweep / n)["seed"] for n in "01"] == [0, 1]


# --- Ray: a local head on 127.0.0.1 -------------------------------------------------------

RAY_ENV = {
    "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
    "RAY_USAGE_STATS_ENABLED": "0",
    "RAY_AUTH_MODE": "token",
    "RAY_AUTH_TOKEN": secrets.token_hex(32),
}
"""For the head and its client: keep Ray on the loopback address (it otherwise swaps
127.0.0.1 for the host's address), no usage reports, and token authentication with a token
of this test run's own (whatever ``~/.ray/auth_token`` holds, and without writing it)."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def processes() -> list[tuple[int, str, str]]:
    """``(pgid, state, command line)`` of every process (zombies included)."""
    ps = subprocess.run(
        ["ps", "-e", "-ww", "-o", "pgid=,stat=,args="], capture_output=True, text=True
    ).stdout
    rows = [line.split(None, 2) for line in ps.splitlines() if line.strip()]
    return [(int(r[0]), r[1], r[2] if len(r) > 2 else "") for r in rows]


def group_alive(pgid: int) -> bool:
    """Whether a process of the group still runs (zombies wait for their parent)."""
    return any(g == pgid and not state.startswith("Z") for g, state, _ in processes())


def stop_group(pgid: int) -> None:
    """Stop the Ray processes this test started: its own process group, by id."""
    for sig, wait_s in ((signal.SIGTERM, 3.0), (signal.SIGKILL, 5.0)):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(pgid, sig)
        deadline = time.monotonic() + wait_s
        while group_alive(pgid) and time.monotonic() < deadline:
            time.sleep(0.2)
        if not group_alive(pgid):
            return


@pytest.fixture
def ray_head() -> Iterator[str]:
    if importlib.util.find_spec("ray") is None:
        pytest.skip("ray is not installed (the `experiments` extra installs it)")
    ray = Path(sys.executable).with_name("ray")
    port = free_port()
    temp_dir = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths
    proc = subprocess.run(
        [
            str(ray),
            "start",
            "--head",
            "--node-ip-address=127.0.0.1",
            f"--port={port}",
            "--num-cpus=2",
            "--include-dashboard=false",
            "--disable-usage-stats",
            f"--temp-dir={temp_dir}",
        ],
        env=dict(os.environ, **RAY_ENV),
        capture_output=True,
        text=True,
        timeout=120,
        start_new_session=True,  # the head's processes share one new process group
    )
    pgid = _pgid_of(temp_dir)
    try:
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert pgid is not None, "no Ray process uses the head's temp dir"
        yield f"127.0.0.1:{port}"
    finally:
        if pgid is not None:
            stop_group(pgid)
        shutil.rmtree(temp_dir, ignore_errors=True)
    assert pgid is None or not group_alive(pgid), "the Ray head outlived its test"


def _pgid_of(temp_dir: str) -> int | None:
    """Process group of the Ray processes that use ``temp_dir`` (the head of this test)."""
    groups = {g for g, _, args in processes() if temp_dir in args}
    assert len(groups) <= 1, groups
    return groups.pop() if groups else None


@pytest.mark.slow
def test_ray_sweep_against_a_local_head(ray_head: str, tmp_path: Path) -> None:
    res = goc(
        "run",
        "-m",
        "hydra/launcher=ray_cluster",
        f"hydra.launcher.ray.init.address={ray_head}",
        *SHORT,
        "max_time=1",
        "seed=0,1,2,3",
        "hydra.sweep.dir=ray_sweep",
        "progress=true",
        cwd=tmp_path,
        env=RAY_ENV,
    )
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    assert "Ray Launcher is launching 4 jobs" in out
    assert f"Connecting to existing Ray cluster at address: {ray_head}" in out
    # Ray workers run elsewhere; the relative sweep dir still lands where goc was started
    sweep = tmp_path / "ray_sweep"
    assert sorted(assert_ran(sweep / n)["seed"] for n in "0123") == [0, 1, 2, 3]
    assert "4 ran, 0 skipped" in out and "4/4 jobs" in res.stderr

"""Unusable run and sweep directories, a full disk, resumes over unparsable files, huge sweeps."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from goc_framework.experiments import jobs, metrics
from goc_framework.experiments.metrics import DiskFullError, write_json

GOC = [sys.executable, "-m", "goc_framework.cli"]
SHORT = ["task=block_stacking", "env=kinematic", "max_time=0.3"]


def goc(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*GOC, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        env=dict(os.environ, HYDRA_FULL_ERROR="0"),
        timeout=timeout,
    )


def assert_one_message(proc: subprocess.CompletedProcess, *parts: str) -> None:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert line.startswith("error: "), proc.stderr
    for part in parts:
        assert part in line, line


LONG = "a" * 300


@pytest.mark.parametrize(
    ("run_dir", "why"),
    [
        ("/dev/null", "/dev/null is not a directory (a character device)"),
        ("/dev/null/x", "/dev/null is not a directory (a character device)"),
        ("/proc/x", "under /proc"),
        (f"out/{LONG}", "is 300 bytes long (at most 255)"),
    ],
)
def test_unusable_run_dir_is_one_message(tmp_path: Path, run_dir: str, why: str) -> None:
    proc = goc("run", f"hydra.run.dir={run_dir}", *SHORT, cwd=tmp_path)
    assert_one_message(proc, f"hydra.run.dir={run_dir} cannot be the run directory", why)
    assert not (tmp_path / "out").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes any directory")
def test_run_dir_without_write_permission(tmp_path: Path) -> None:
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    try:
        proc = goc("run", f"hydra.run.dir={locked}/run", *SHORT, cwd=tmp_path)
    finally:
        locked.chmod(0o700)
    assert_one_message(proc, f"{locked} is not writable")


def test_unusable_sweep_dirs(tmp_path: Path) -> None:
    proc = goc("run", "-m", "hydra.sweep.dir=/dev/null", "seed=0,1", *SHORT, cwd=tmp_path)
    assert_one_message(proc, "hydra.sweep.dir=/dev/null cannot be the sweep directory")
    proc = goc(
        "run", "-m", f"hydra.sweep.dir={tmp_path}/s", f"hydra.sweep.subdir={LONG}", "seed=0,1",
        *SHORT, cwd=tmp_path,
    )  # fmt: skip
    assert_one_message(proc, f"hydra.sweep.subdir={LONG} cannot be used", "300 bytes long")
    assert not (tmp_path / "s").exists()


# --- a full disk: /dev/full answers every write with ENOSPC ---------------------------------


def _full_tmp(tmp: Path):
    tmp.touch()  # the temporary file exists, as it would; its writes go to /dev/full
    return open("/dev/full", "w", encoding="utf-8")


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (Linux)")
def test_full_disk_names_the_file_and_leaves_no_tmp(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "metrics.json").write_text('{"old": 1}\n')
    monkeypatch.setattr(metrics, "_open_tmp", _full_tmp)
    with pytest.raises(DiskFullError, match=r"metrics\.json: cannot write it: no space left"):
        write_json(tmp_path / "metrics.json", {"status": "ok"})
    with pytest.raises(DiskFullError, match=r"cycles\.csv"):
        metrics.write_outputs(tmp_path, {}, [], [])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"]
    assert (tmp_path / "metrics.json").read_text() == '{"old": 1}\n'  # left as it was


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (Linux)")
def test_full_disk_under_the_run_log_is_exit_2(tmp_path: Path) -> None:
    proc = goc(
        "run", f"hydra.run.dir={tmp_path}/run",
        "hydra.job_logging.handlers.file.filename=/dev/full", *SHORT, cwd=tmp_path,
    )  # fmt: skip
    assert_one_message(proc, "/dev/full: cannot write it: no space left on device")
    assert "Logging error" not in proc.stderr


# --- resumes never overwrite what they cannot parse ------------------------------------------


def test_resume_keeps_a_metrics_json_it_cannot_parse(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    args = ["run", "-m", f"hydra.sweep.dir={sweep}", "seed=0,1", *SHORT]
    first = goc(*args, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    huge = sweep / "0" / "metrics.json"
    huge.write_bytes(b'{"status": "ok", "cycles": ' + b"7" * 5000 + b"}\n")
    before = huge.read_bytes()
    again = goc(*args, cwd=tmp_path)
    assert huge.read_bytes() == before  # byte-identical: neither an error record nor a rerun
    assert again.returncode == 2, again.stderr
    assert "Traceback" not in again.stderr
    assert "cannot be parsed" in again.stderr and "left as it is" in again.stderr
    assert "1 skipped" in again.stdout + again.stderr  # job 1 was finished


def test_finished_raises_on_json_it_cannot_parse(tmp_path: Path) -> None:
    (tmp_path / "metrics.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(jobs.UnparsableMetricsError, match="RecursionError"):
        jobs.finished(tmp_path, "abc")
    (tmp_path / "metrics.json").write_text('{"x": ' + "1" * 5000 + "}")
    with pytest.raises(jobs.UnparsableMetricsError, match="4300 digits"):
        jobs.finished(tmp_path, "abc")


# --- huge sweeps start at once; log lines name the swept values ------------------------------


def test_huge_sweep_starts_its_first_job_and_names_its_job_count(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [*GOC, "run", "-m", "seed=range(0,100000)", f"hydra.sweep.dir={tmp_path}/s", *SHORT],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=dict(os.environ, HYDRA_FULL_ERROR="0"),
    )
    lines: list[str] = []
    deadline = time.monotonic() + 120  # a bound for a loaded machine, not the measure
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if "[seed=0] block_stacking seed=0: success=" in line or time.monotonic() > deadline:
                break
    finally:
        proc.kill()
        proc.wait(timeout=30)
    text = "".join(lines)
    assert "100000 jobs over seed" in text, text
    assert "[seed=0] block_stacking seed=0: success=" in text, text


def test_sweep_log_lines_name_the_swept_values(tmp_path: Path) -> None:
    proc = goc(
        "run", "-m", f"hydra.sweep.dir={tmp_path}/s", "disturbance=none,knock_out", *SHORT,
        cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout + proc.stderr
    assert "2 jobs over disturbance" in out
    assert "[disturbance=none] block_stacking seed=0" in out
    assert "[disturbance=knock_out] block_stacking seed=0" in out
    log = (tmp_path / "s" / "1" / "cli.log").read_text()
    assert "[disturbance=knock_out]" in log


def test_swept_value_that_does_not_compose_is_refused_before_any_job(tmp_path: Path) -> None:
    proc = goc(
        "run", "-m", f"hydra.sweep.dir={tmp_path}/s", "seed=0,1,2", "env=kinematic,nope",
        "max_time=0.3", cwd=tmp_path,
    )  # fmt: skip
    assert_one_message(proc, "sweep job 1 (seed=0 env=nope", "cannot be composed (no job ran)")
    assert not (tmp_path / "s" / "0" / "metrics.json").exists()

"""One job of a sweep, seen from inside it: skip-if-finished, failure records, job markers.

A job's run directory is finished when its ``metrics.json`` is readable, records status
``"ok"`` and carries the same configuration fingerprint (``config_sha256``) as the job about
to run. A job that raises leaves a ``metrics.json`` with ``success: false``,
``status: "error"``, the error and its traceback, so a sweep keeps every other result.
A resume never overwrites a ``metrics.json`` that is JSON but cannot be parsed here (an
integer of more than 4300 digits, nesting deeper than Python's recursion limit): the job
fails with :class:`UnparsableMetricsError` and leaves the file as it is.
Each job of a multirun also drops a marker ``<sweep dir>/.goc_jobs/<job number>.json``
(its status and directory), which the launching process counts for its progress bar and
its summary (:mod:`goc_framework.experiments.sweep`).
"""

from __future__ import annotations

import hashlib
import json
import traceback
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from goc_framework.errors import GocError
from goc_framework.experiments.metrics import DiskFullError, write_json

UNHASHED_KEYS = ("skip_finished", "progress")
"""Config keys that change how a job runs, not what it computes."""
MARKER_DIR = ".goc_jobs"
"""Folder of the job markers inside a sweep directory."""


def fingerprint(cfg: DictConfig) -> str:
    """SHA-256 of the job's resolved configuration (without :data:`UNHASHED_KEYS`).

    Args:
        cfg: The job's configuration (Hydra's ``hydra`` node is not part of it).

    Returns:
        A hex digest that changes whenever a key that affects the results does.
    """
    data = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(data, dict)
    for key in (*UNHASHED_KEYS, "hydra"):  # a config composed with Hydra's own node
        data.pop(key, None)
    text = json.dumps(data, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


class UnparsableMetricsError(GocError):
    """A job's ``metrics.json`` is JSON that cannot be parsed here; it is left as it is.

    Attributes:
        path: The file.
    """

    def __init__(self, path: Path, reason: str) -> None:
        self.path = path
        super().__init__(
            f"{path} cannot be parsed ({reason}); left as it is and the job not run again "
            "over it: move the file away (or pass skip_finished=false) to run the job again"
        )


def finished(out_dir: Path, config_sha256: str) -> tuple[bool, str]:
    """Whether ``out_dir`` holds a complete, successful-to-run job of this configuration.

    A file that is not JSON at all (``{trunc``, binary) is not a finished job's (the job
    writes it atomically) and the job runs again; JSON that Python cannot parse (an
    integer of more than 4300 digits: a ``ValueError``; too deep: a ``RecursionError``)
    may be one, and is never overwritten.

    Args:
        out_dir: The job's run directory.
        config_sha256: :func:`fingerprint` of the job about to run.

    Returns:
        ``(finished, why)``; ``why`` says what is missing or different when not finished.

    Raises:
        UnparsableMetricsError: ``metrics.json`` is JSON this process cannot parse.
    """
    path = out_dir / "metrics.json"
    if not path.is_file():
        return False, "no metrics.json"
    try:
        metrics = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return False, "metrics.json is unreadable"
    except (ValueError, RecursionError) as exc:  # int digits over 4300, too deep
        reason = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise UnparsableMetricsError(path, f"{type(exc).__name__}: {reason}") from None
    if not isinstance(metrics, dict):
        return False, "metrics.json is not an object"
    if metrics.get("status") != "ok":
        return False, f"status is {metrics.get('status')!r}"
    if metrics.get("config_sha256") != config_sha256:
        return False, "its configuration differs"
    return True, "finished"


def _safe(cfg: DictConfig, key: str) -> Any:
    """``cfg[key]`` resolved, or its text when it does not resolve."""
    try:
        return OmegaConf.select(cfg, key)
    except Exception:  # a broken interpolation must not hide the job's own error
        return str(OmegaConf.select(cfg, key, throw_on_resolution_failure=False))


def failure_metrics(cfg: DictConfig, exc: BaseException, config_sha256: str) -> dict[str, Any]:
    """The ``metrics.json`` of a job that raised ``exc``.

    Args:
        cfg: The job's configuration.
        exc: The exception.
        config_sha256: :func:`fingerprint` of the job.

    Returns:
        ``success: false``, ``status: "error"``, ``error`` (the message), ``error_type``,
        ``config_error`` (whether it is a :class:`~goc_framework.errors.GocError`: bad
        input rather than a bug or a crash), ``traceback``, ``reason`` and what is known
        of the condition (task, seed, planner, env, disturbance).
    """
    seed = _safe(cfg, "seed")
    return {
        "success": False,
        "status": "error",
        "reason": f"{type(exc).__name__}: {exc}",
        "error": str(exc),
        "error_type": type(exc).__name__,
        "config_error": isinstance(exc, GocError),
        "traceback": "".join(traceback.format_exception(exc)),
        "task": str(_safe(cfg, "task")),
        "seed": seed if isinstance(seed, int) else str(seed),
        "config": {
            "planner": str(_safe(cfg, "planner.name")),
            "env": str(_safe(cfg, "env.name")),
            "disturbance": str(_safe(cfg, "disturbance.kind")),
        },
        "config_sha256": config_sha256,
    }


def record_failure(out_dir: Path, cfg: DictConfig, exc: BaseException, config_sha256: str) -> None:
    """Write :func:`failure_metrics` to ``out_dir/metrics.json``.

    Nothing is written for an :class:`UnparsableMetricsError` (the file it names is kept).

    Raises:
        DiskFullError: The record does not fit on the device either; when ``exc`` was a
            full disk already, that one (naming the first file that did not fit).
    """
    if isinstance(exc, UnparsableMetricsError):
        return
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        write_json(out_dir / "metrics.json", failure_metrics(cfg, exc, config_sha256))
    except DiskFullError:
        if isinstance(exc, DiskFullError):
            raise exc from None
        raise


def mark_job(sweep_dir: Path, num: int, out_dir: Path, status: str, error: str = "") -> None:
    """Drop the marker of job ``num``: ``{num, dir, status, error}``.

    Args:
        sweep_dir: The sweep directory.
        num: Hydra's job number.
        out_dir: The job's run directory.
        status: ``"ok"``, ``"skipped"``, ``"error"`` or ``"config_error"``.
        error: The error message, for failed jobs.
    """
    folder = sweep_dir / MARKER_DIR
    folder.mkdir(parents=True, exist_ok=True)
    write_json(
        folder / f"{num}.json",
        {"num": num, "dir": str(out_dir), "status": status, "error": error},
    )


def read_marks(sweep_dir: Path) -> list[dict[str, Any]]:
    """Every readable job marker of ``sweep_dir``, by job number."""
    folder = sweep_dir / MARKER_DIR
    if not folder.is_dir():
        return []
    marks = []
    for path in folder.glob("*.json"):
        try:
            marks.append(json.loads(path.read_text()))
        except (OSError, json.JSONDecodeError):
            continue
    return sorted(marks, key=lambda m: int(m.get("num", -1)))


def count_marks(sweep_dir: Path) -> int:
    """How many jobs of ``sweep_dir`` have ended (cheap: counts marker files)."""
    folder = sweep_dir / MARKER_DIR
    if not folder.is_dir():
        return 0
    return sum(1 for p in folder.iterdir() if p.suffix == ".json" and not p.name.startswith("."))


def clear_marks(sweep_dir: Path) -> None:
    """Remove the markers of an earlier sweep into ``sweep_dir``."""
    folder = sweep_dir / MARKER_DIR
    if folder.is_dir():
        for path in folder.iterdir():
            path.unlink(missing_ok=True)

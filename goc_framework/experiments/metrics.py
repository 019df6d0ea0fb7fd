"""Episode metrics and the per-cycle table (``metrics.json``, ``cycles.csv``)."""

from __future__ import annotations

import contextlib
import csv
import errno
import io
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from goc_framework.errors import ConfigError, GocError
from goc_framework.interfaces.events import Backtrack, Event, Reassign, TrackingFault
from goc_framework.interfaces.planner import CycleRecord

SLOTS = ("waypoint", "timing", "horizon")
PERCENTILES = (50, 95, 99)
"""The percentiles of the cycle times in ``metrics.json`` and ``goc bench`` [%]."""


def cycle_stats(xs: np.ndarray, suffix: str) -> dict[str, float]:
    """Average, percentiles and maximum of cycle times.

    Args:
        xs: Cycle times [s] (at least one).
        suffix: The keys' ending: ``"s"`` (wall) or ``"cpu_s"`` (CPU).

    Returns:
        ``avg_cycle_<suffix>``, ``p50_cycle_<suffix>``, ``p95_cycle_<suffix>``,
        ``p99_cycle_<suffix>`` and ``max_cycle_<suffix>`` [s]; the percentiles are numpy's
        (linear interpolation between the closest ranks).
    """
    pct = np.percentile(xs, PERCENTILES)
    return {
        f"avg_cycle_{suffix}": float(xs.mean()),
        **{f"p{p}_cycle_{suffix}": float(v) for p, v in zip(PERCENTILES, pct, strict=True)},
        f"max_cycle_{suffix}": float(xs.max()),
    }


def measures_cpu(records: Sequence[CycleRecord]) -> bool:
    """Whether the planner recorded CPU times (:attr:`CycleRecord.cpu`) in any cycle."""
    return any(r.cpu for r in records)


def summarize(records: Sequence[CycleRecord], events: Sequence[Event]) -> dict[str, Any]:
    """Cycle-time statistics and event counts.

    A cycle without a ``total`` time (the last one of a finished episode, which plans
    nothing) counts as 0 s, of wall and of CPU time alike.

    Returns:
        ``cycles``, ``avg_cycle_s``, ``max_cycle_s``, ``p50_cycle_s``, ``p95_cycle_s``,
        ``p99_cycle_s`` (wall time of a whole cycle [s]), ``avg_cycle_cpu_s``,
        ``p50_cycle_cpu_s``, ``p95_cycle_cpu_s``, ``p99_cycle_cpu_s``, ``max_cycle_cpu_s``
        (CPU time of the planner's thread [s]; ``None`` when the planner records none),
        ``backtracks``, ``reassignments``, ``tracking_faults``, ``solver_failures`` (per
        slot) and ``subproblems: {slot: {avg_s, max_s, avg_cpu_s, max_cpu_s}}`` [s] over
        the cycles that ran the slot (0 when none did; the CPU ones ``None`` when the
        planner records no CPU times).
    """
    totals = np.array([r.times.get("total", 0.0) for r in records]) if records else np.zeros(1)
    wall = cycle_stats(totals, "s")
    timed = measures_cpu(records)
    if timed:
        cpu: dict[str, float | None] = dict(
            cycle_stats(np.array([r.cpu.get("total", 0.0) for r in records]), "cpu_s")
        )
    else:
        cpu = dict.fromkeys(cycle_stats(np.zeros(1), "cpu_s"))
    subs: dict[str, dict[str, float | None]] = {}
    for slot in SLOTS:
        xs = np.array([r.times[slot] for r in records if slot in r.times])
        cs = np.array([r.cpu[slot] for r in records if slot in r.cpu])
        subs[slot] = {
            "avg_s": float(xs.mean()) if xs.size else 0.0,
            "max_s": float(xs.max()) if xs.size else 0.0,
            "avg_cpu_s": (float(cs.mean()) if cs.size else 0.0) if timed else None,
            "max_cpu_s": (float(cs.max()) if cs.size else 0.0) if timed else None,
        }
    failures = {slot: sum(slot in r.failures for r in records) for slot in SLOTS}
    return {
        "cycles": len(records),
        "avg_cycle_s": wall["avg_cycle_s"],
        "max_cycle_s": wall["max_cycle_s"],
        **{f"p{p}_cycle_s": wall[f"p{p}_cycle_s"] for p in PERCENTILES},
        **cpu,
        "backtracks": sum(isinstance(e, Backtrack) for e in events),
        "reassignments": sum(isinstance(e, Reassign) for e in events),
        "tracking_faults": sum(isinstance(e, TrackingFault) for e in events),
        "solver_failures": failures,
        "subproblems": subs,
    }


CSV_FIELDS = (
    "cycle",
    "t",
    "total_s",
    "waypoint_s",
    "timing_s",
    "horizon_s",
    "solves",
    "assignment",
    "remaining",
    "n_remaining",
    "events",
    "failures",
    "total_cpu_s",
    "waypoint_cpu_s",
    "timing_cpu_s",
    "horizon_cpu_s",
)
"""The columns of ``cycles.csv``; the CPU times come last, after the columns older files have."""


def record_row(i: int, r: CycleRecord) -> dict[str, Any]:
    """One ``cycles.csv`` row.

    A stage the cycle did not run is empty; so are the CPU columns of a planner that records
    no CPU times. A cycle that timed nothing (the last of a finished episode) has 0 totals.
    """
    return {
        "cycle": i,
        "t": round(r.t, 6),
        "total_s": r.times.get("total", 0.0),
        **{f"{s}_s": r.times.get(s, "") for s in SLOTS},
        "solves": r.solves,
        "assignment": " ".join(map(str, r.assign)),
        "remaining": " ".join(r.remaining),
        "n_remaining": len(r.remaining),
        "events": "; ".join(f"{e.type}:{getattr(e, 'node', '')}".rstrip(":") for e in r.events),
        "failures": " ".join(r.failures),
        "total_cpu_s": r.cpu.get("total", "" if r.times else 0.0),  # as total_s: 0 untimed
        **{f"{s}_cpu_s": r.cpu.get(s, "") for s in SLOTS},
    }


def write_outputs(
    out_dir: Path,
    metrics: dict[str, Any],
    records: Sequence[CycleRecord],
    events: Sequence[Event],
) -> None:
    """Write ``cycles.csv``, ``events.json`` and, last, ``metrics.json`` into ``out_dir``.

    ``metrics.json`` is written last and atomically, so a run directory holding a
    readable ``metrics.json`` holds the other files too (sweeps rely on this to skip
    finished jobs). Each file is written atomically (:func:`write_text`).

    Raises:
        DiskFullError: No space left on the device, naming the file.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    table = io.StringIO(newline="")
    writer = csv.DictWriter(table, fieldnames=CSV_FIELDS)
    writer.writeheader()
    for i, r in enumerate(records):
        writer.writerow(record_row(i, r))
    write_text(out_dir / "cycles.csv", table.getvalue())
    write_json(out_dir / "events.json", [e.as_dict() for e in events])
    write_json(out_dir / "metrics.json", metrics)


DISK_FULL = frozenset({errno.ENOSPC, errno.EDQUOT})
"""The errors of a full disk (or an exhausted quota): bad input of the run, exit 2."""


class DiskFullError(GocError):
    """A file could not be written: no space left on its device (or the quota is used up).

    Attributes:
        path: The file.
    """

    def __init__(self, path: Path | str, cause: OSError | None = None) -> None:
        self.path = Path(path)
        quota = cause is not None and cause.errno == errno.EDQUOT
        why = "disk quota exceeded" if quota else "no space left on device"
        super().__init__(f"{path}: cannot write it: {why}")


def disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` is an ``OSError`` of a full disk (``ENOSPC``, ``EDQUOT``)."""
    return isinstance(exc, OSError) and exc.errno in DISK_FULL


def _open_tmp(tmp: Path) -> Any:
    """Create and open the temporary file of :func:`write_text` (tests replace it)."""
    return tmp.open("x", encoding="utf-8", newline="")


def write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically: a temporary file beside it, then a rename.

    The temporary file (``.NAME.PID.tmp``) is removed whatever happens, so a failed write
    leaves ``path`` as it was and nothing else behind.

    Raises:
        DiskFullError: The device is full (``ENOSPC``) or the quota used up (``EDQUOT``).
        OSError: Any other failure to write.
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.unlink(missing_ok=True)  # left by a killed process of the same id
    try:
        with _open_tmp(tmp) as f:
            f.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        if disk_full(exc):
            raise DiskFullError(path, exc) from exc
        raise
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)  # gone after the rename; a failed write's remains


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON atomically (:func:`write_text`).

    Args:
        path: The file to write.
        data: JSON-serialisable data (numpy arrays and scalars are converted).

    Raises:
        DiskFullError: No space left on the device (nothing is left behind).
    """
    write_text(path, json.dumps(data, indent=2, default=_jsonable) + "\n")


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return str(x)


def check_out_file(path: Path, kind: str) -> None:
    """Raise unless ``path`` can be the ``kind`` file an ``--out`` option names.

    Checked before any work, so bad input fails before anything is printed or run.

    Args:
        path: The file to be written.
        kind: What it holds, for the message (``"JSON"``, ``"CSV"``).

    Raises:
        ConfigError: ``path`` is a directory, or its directory does not exist.
    """
    if path.is_dir():
        raise ConfigError(f"--out {path}: is a directory; give the {kind} file's name")
    if not path.parent.is_dir():
        raise ConfigError(f"--out {path}: the directory {path.parent} does not exist")

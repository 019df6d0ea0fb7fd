"""Episode metrics and the per-cycle table (``metrics.json``, ``cycles.csv``)."""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from goc_framework.errors import ConfigError
from goc_framework.interfaces.events import Backtrack, Event, Reassign, TrackingFault
from goc_framework.interfaces.planner import CycleRecord

SLOTS = ("waypoint", "timing", "horizon")


def summarize(records: Sequence[CycleRecord], events: Sequence[Event]) -> dict[str, Any]:
    """Cycle-time statistics and event counts.

    Returns:
        ``cycles``, ``avg_cycle_s``, ``max_cycle_s``, ``backtracks``, ``reassignments``,
        ``tracking_faults``,
        ``solver_failures`` (per slot) and ``subproblems: {slot: {avg_s, max_s}}``.
    """
    totals = np.array([r.times.get("total", 0.0) for r in records]) if records else np.zeros(1)
    subs = {}
    for slot in SLOTS:
        xs = np.array([r.times[slot] for r in records if slot in r.times])
        subs[slot] = {
            "avg_s": float(xs.mean()) if xs.size else 0.0,
            "max_s": float(xs.max()) if xs.size else 0.0,
        }
    failures = {slot: sum(slot in r.failures for r in records) for slot in SLOTS}
    return {
        "cycles": len(records),
        "avg_cycle_s": float(totals.mean()),
        "max_cycle_s": float(totals.max()),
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
)


def record_row(i: int, r: CycleRecord) -> dict[str, Any]:
    """One ``cycles.csv`` row."""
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
    finished jobs).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    with (out_dir / "cycles.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        writer.writeheader()
        for i, r in enumerate(records):
            writer.writerow(record_row(i, r))
    write_json(out_dir / "events.json", [e.as_dict() for e in events])
    write_json(out_dir / "metrics.json", metrics)


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON atomically (a temporary file, then a rename).

    Args:
        path: The file to write.
        data: JSON-serialisable data (numpy arrays and scalars are converted).
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_jsonable) + "\n")
    os.replace(tmp, path)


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

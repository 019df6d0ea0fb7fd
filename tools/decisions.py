#!/usr/bin/env python3
"""Record or check the planner's decisions on a fixed set of runs.

A restructure must change no decision the planner makes. This script runs a fixed set of
episodes with the installed ``goc`` command and keeps, per run, ``events.json`` (every
progress, backtrack, reassignment, infeasibility and disturbance, with its time and values)
and the ``assignment`` column of ``cycles.csv`` (run-length encoded). ``record`` writes
them to the reference file; ``check`` runs the set again and reports every difference.

Numbers inside events compare within :data:`VALUE_TOL` (rounding), everything else
exactly. Every run has no cycle budget (``planner.cycle_budget=null``): each assignment search then
runs to its end in the cycle that starts it, in that cycle (no search worker), so the
decisions do not depend on the machine's speed or load.

Physics and BLAS round differently on different processors, so record and check on the
same machine; this is why the check is not part of CI.

Usage::

    python tools/decisions.py record [--out tools/decisions_reference.json]
    python tools/decisions.py check  [--ref tools/decisions_reference.json]
    python tools/decisions.py check --only kinematic   # runs whose name contains this
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_REF = ROOT / "tools" / "decisions_reference.json"

RUNS: dict[str, list[str]] = {
    **{
        f"kinematic_block_stacking_seed{s}": ["task=block_stacking", "env=kinematic", f"seed={s}"]
        for s in range(5)
    },
    **{
        f"kinematic_block_stacking_mix_seed{s}": [
            "task=block_stacking",
            "env=kinematic",
            "disturbance=mix",
            f"seed={s}",
        ]
        for s in range(3)
    },
    "kinematic_multi_stacking_11x4_seed0": [
        "task=multi_stacking_11x4",
        "env=kinematic",
        "seed=0",
    ],
    "maniskill_block_stacking_seed0": ["task=block_stacking", "env=maniskill", "seed=0"],
}
"""Run name -> ``goc run`` overrides."""

VALUE_TOL = 1e-9
"""Numbers in events (positions [m], violations) count as the same within this, relative to
their size or 1: a decision is which event happens in which cycle, with which agents and
nodes; a backend whose iterates differ only by rounding changes none (times are on the
cycle grid and compare exactly all the same, to far better than this)."""

UNTIMED = ["planner.cycle_budget=null"]
"""Added to every run: decisions that do not depend on the machine's speed."""


def _goc() -> str:
    exe = Path(sys.executable).with_name("goc")
    return str(exe) if exe.exists() else "goc"


def _rle(column: list[str]) -> list[list[Any]]:
    out: list[list[Any]] = []
    for value in column:
        if out and out[-1][0] == value:
            out[-1][1] += 1
        else:
            out.append([value, 1])
    return out


def run_one(name: str, overrides: list[str], work: Path) -> dict[str, Any]:
    """Run one episode and return its decisions."""
    run_dir = work / name
    cmd = [
        _goc(),
        "run",
        *overrides,
        *UNTIMED,
        f"hydra.run.dir={run_dir}",
        "progress=false",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    if proc.returncode != 0:
        raise SystemExit(f"{name}: goc run exited {proc.returncode}\n{proc.stderr[-3000:]}")
    events = json.loads((run_dir / "events.json").read_text())
    with (run_dir / "cycles.csv").open(newline="") as f:
        assignment = [row["assignment"] for row in csv.DictReader(f)]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    return {
        "overrides": overrides,
        "success": metrics["success"],
        "cycles": len(assignment),
        "events": events,
        "assignment": _rle(assignment),
    }


def _selected(only: str | None) -> dict[str, list[str]]:
    runs = {k: v for k, v in RUNS.items() if only is None or only in k}
    if not runs:
        raise SystemExit(f"no run matches {only!r}; runs: {', '.join(RUNS)}")
    return runs


def run_all(only: str | None) -> dict[str, Any]:
    """Decisions of every selected run."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="goc-decisions-") as tmp:
        for name, overrides in _selected(only).items():
            out[name] = run_one(name, overrides, Path(tmp))
            sys.stderr.write(
                f"{name}: success={out[name]['success']} cycles={out[name]['cycles']} "
                f"events={len(out[name]['events'])}\n"
            )
    return out


def _first_difference(a: Any, b: Any, path: str = "") -> str | None:
    if type(a) is not type(b):
        return f"{path}: {a!r} != {b!r}"
    if isinstance(a, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{path}.{k}: only in {'reference' if k in a else 'this run'}"
            if diff := _first_difference(a[k], b[k], f"{path}.{k}"):
                return diff
        return None
    if isinstance(a, list):
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            if diff := _first_difference(x, y, f"{path}[{i}]"):
                return diff
        if len(a) != len(b):
            return f"{path}: length {len(a)} != {len(b)}"
        return None
    if isinstance(a, float) and isinstance(b, float):
        close = abs(a - b) <= VALUE_TOL * max(1.0, abs(a), abs(b))
        return None if close else f"{path}: {a!r} != {b!r}"
    return None if a == b else f"{path}: {a!r} != {b!r}"


def main() -> int:
    """Command line; exit 1 when a check finds a difference."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", choices=("record", "check"))
    parser.add_argument("--ref", "--out", dest="ref", type=Path, default=DEFAULT_REF)
    parser.add_argument("--only", help="only the runs whose name contains this")
    ns = parser.parse_args()
    now = run_all(ns.only)
    if ns.mode == "record":
        ns.ref.write_text(json.dumps(now, indent=1) + "\n")
        sys.stderr.write(f"wrote {ns.ref} ({len(now)} runs)\n")
        return 0
    ref = json.loads(ns.ref.read_text())
    bad = 0
    for name, got in now.items():
        diff = _first_difference(ref[name], got, name)
        sys.stdout.write(f"{name}: {'identical' if diff is None else 'DIFFERS ' + diff}\n")
        bad += diff is not None
    sys.stdout.write(f"{len(now) - bad} identical, {bad} differ\n")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

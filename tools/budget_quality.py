"""Compares the budgeted assignment search with the search run to its end in one cycle.

Runs the stacking cells ``(N, M)``, ``N`` in 5, 8, 11 and ``M`` in 2, 3, 4, seeds 0-4, in
the kinematic world with ground-truth perception and the default backends, once with the
default ``planner.cycle_budget`` and once with ``planner.cycle_budget=null`` (every search
to its end in the cycle that starts it: the reference), single-threaded, and prints a
Markdown table per cell: successes, mean makespan and mean total path length of each, and
their ratios. ``docs/performance.md`` carries its output.

``--search-workers 1`` runs the budgeted mode with the assignment search in a worker process
(``planner.search_workers``).

Usage: ``OMP_NUM_THREADS=1 python tools/budget_quality.py [--seeds 5] [--search-workers 0|1]
[--out FILE.json]``
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from typing import Any

import numpy as np

from goc_framework import registry
from goc_framework.experiments.bench import make_planner
from goc_framework.experiments.episode import run_episode
from goc_framework.model.task_file import load_task
from goc_framework.mpc.options import DEFAULT_CYCLE_BUDGET
from goc_framework.perception.sources import GroundTruth

CELLS = [(n, m) for m in (2, 3, 4) for n in (5, 8, 11)]
MODES: dict[str, dict[str, Any]] = {"budget": {}, "null": {"cycle_budget": None}}
"""Planner options of each mode: the default budget, and none (the reference)."""


def run_cell(n: int, m: int, seeds: Sequence[int], workers: int = 0) -> dict[str, Any]:
    """Both modes on one cell: per mode, successes, makespans [s], path lengths [m]."""
    task = load_task(f"multi_stacking_{n}x{m}")
    out: dict[str, Any] = {"cell": f"{n}x{m}"}
    for mode, given in MODES.items():
        options = {**given, "search_workers": workers} if mode == "budget" else given
        runs = []
        for seed in seeds:
            world = registry.create("env", "kinematic")
            res = run_episode(world, GroundTruth(), make_planner(**options), task, seed, 120.0)
            runs.append(res.metrics)
        out[mode] = {
            "successes": sum(bool(r["success"]) for r in runs),
            "makespan_s": [r["makespan_s"] for r in runs],
            "path_m": [r["total_path_length_m"] for r in runs],
            "max_cycle_cpu_s": max(r["max_cycle_cpu_s"] for r in runs),
        }
    return out


def _mean(values: list[float | None]) -> float:
    return float(np.mean([v for v in values if v is not None])) if values else float("nan")


def table(rows: list[dict[str, Any]], seeds: int) -> str:
    """The Markdown table of :func:`run_cell` rows."""
    lines = [
        "| cell | success budget / null | makespan s budget / null | ratio "
        "| path m budget / null | ratio |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        b, z = r["budget"], r["null"]
        mb, mz = _mean(b["makespan_s"]), _mean(z["makespan_s"])
        pb, pz = _mean(b["path_m"]), _mean(z["path_m"])
        lines.append(
            f"| {r['cell']} | {b['successes']}/{seeds} / {z['successes']}/{seeds} "
            f"| {mb:.2f} / {mz:.2f} | {mb / mz:.3f} | {pb:.2f} / {pz:.2f} | {pb / pz:.3f} |"
        )
    return "\n".join(lines)


def main() -> None:
    """Run every cell and print the table (and write the rows as JSON with ``--out``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--search-workers", type=int, choices=(0, 1), default=0)
    parser.add_argument("--out", default=None)
    ns = parser.parse_args()
    seeds = list(range(ns.seeds))
    rows = [run_cell(n, m, seeds, ns.search_workers) for n, m in CELLS]
    if ns.out:
        with open(ns.out, "w") as f:
            json.dump({"cycle_budget_s": DEFAULT_CYCLE_BUDGET, "rows": rows}, f, indent=1)
    print(table(rows, ns.seeds))  # noqa: T201 (a script's output)


if __name__ == "__main__":
    main()

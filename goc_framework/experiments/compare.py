"""``goc compare``: re-solve recorded subproblems with several backends, side by side.

For each backend of a slot, every recorded instance is solved in its recorded order (so
warm-starting backends see the sequence a run produced) and timed. The table reports the
median / p95 / max solve time, the failures, the max constraint violation, and the
objective gap to the best backend on each instance, ``(f - f_best) / max(1, |f_best|)``.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from goc_framework import registry
from goc_framework.errors import ConfigError, choices
from goc_framework.experiments.recording import SLOTS


@dataclass
class Row:
    """One line of the comparison table."""

    slot: str
    backend: str
    instances: int
    median_ms: float
    p95_ms: float
    max_ms: float
    failures: int
    max_violation: float
    median_gap: float
    max_gap: float


def parse_selection(arg: str) -> tuple[str, list[str]]:
    """``"solver/horizon=piqp,clarabel"`` -> ``("horizon", ["piqp", "clarabel"])``.

    Raises:
        ConfigError: Not of that form, or an unknown slot.
    """
    key, sep, value = arg.partition("=")
    slot = key.removeprefix("solver/").removeprefix("solver.")
    names = [n.strip() for n in value.split(",") if n.strip()]
    if not sep or slot not in SLOTS or not names:
        raise ConfigError(
            f"cannot read {arg!r}: expected solver/SLOT=NAME[,NAME...] with SLOT one of "
            f"{choices(SLOTS)}"
        )
    return slot, names


def quality(slot: str, problem: Any, solution: Any) -> tuple[float, float]:
    """``(objective, max violation)`` of a solution, computed from the problem alone."""
    if slot == "waypoint":
        from goc_framework.planning.problems.waypoint import solution_quality as waypoint_quality

        return waypoint_quality(problem, solution)
    if slot == "timing":
        from goc_framework.planning.problems.timing import solution_quality as timing_quality

        return timing_quality(problem, solution)
    from goc_framework.planning.problems.horizon import solution_quality as horizon_quality

    return horizon_quality(problem, solution)


def _solve(slot: str, solver: Any, problem: Any, start: Any) -> tuple[Any, float]:
    t0 = time.perf_counter()
    sol = solver.solve(problem, start) if slot == "waypoint" else solver.solve(problem)
    return sol, time.perf_counter() - t0


def compare_slot(
    slot: str, names: Sequence[str], instances: Sequence[tuple[Any, Any]]
) -> list[Row]:
    """Solve every instance with every named backend and summarise."""
    if not instances:
        raise ConfigError(f"the problems file has no {slot} instances")
    results: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
    for name in names:
        solver = registry.create(slot, name)
        run_times: list[float] = []
        run_objs: list[float] = []
        run_viols: list[float] = []
        run_ok: list[bool] = []
        for problem, start in instances:
            sol, dt = _solve(slot, solver, problem, start)
            run_obj, run_viol = quality(slot, problem, sol)
            run_times.append(dt)
            run_objs.append(run_obj)
            run_viols.append(run_viol)
            run_ok.append(bool(sol.success))
        results[name] = (
            np.array(run_times),
            np.array(run_objs),
            np.array(run_viols),
            np.array(run_ok),
        )
    objs = np.array([np.where(r[3], r[1], np.inf) for r in results.values()])
    best = objs.min(axis=0)
    rows = []
    for name, (times, obj, viol, ok) in results.items():
        valid = ok & np.isfinite(best)
        gap = (obj[valid] - best[valid]) / np.maximum(1.0, np.abs(best[valid]))
        rows.append(
            Row(
                slot=slot,
                backend=name,
                instances=len(times),
                median_ms=1e3 * float(np.median(times)),
                p95_ms=1e3 * float(np.percentile(times, 95)),
                max_ms=1e3 * float(times.max()),
                failures=int((~ok).sum()),
                max_violation=float(viol.max()),
                median_gap=float(np.median(gap)) if gap.size else float("nan"),
                max_gap=float(gap.max()) if gap.size else float("nan"),
            )
        )
    return rows


HEADER = (
    "backend",
    "instances",
    "median ms",
    "p95 ms",
    "max ms",
    "failures",
    "max violation",
    "median gap",
    "max gap",
)


def markdown(rows: Sequence[Row]) -> str:
    """The table as Markdown, one section per slot."""
    out = []
    for slot in dict.fromkeys(r.slot for r in rows):
        out += [f"### {slot}\n", "| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
        for r in (r for r in rows if r.slot == slot):
            cells = [
                r.backend,
                str(r.instances),
                f"{r.median_ms:.3f}",
                f"{r.p95_ms:.3f}",
                f"{r.max_ms:.3f}",
                str(r.failures),
                f"{r.max_violation:.2e}",
                f"{r.median_gap:.2e}",
                f"{r.max_gap:.2e}",
            ]
            out.append("| " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


def write_csv(rows: Sequence[Row], path: Path) -> None:
    """Write the rows as CSV.

    Raises:
        ConfigError: The file cannot be written.
    """
    try:
        with path.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=[fd.name for fd in fields(Row)])
            writer.writeheader()
            for r in rows:
                writer.writerow(asdict(r))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot write the CSV ({exc.strerror or exc})") from None

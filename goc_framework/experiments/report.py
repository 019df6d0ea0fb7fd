"""``goc report DIR``: a sweep's ``metrics.json`` files in the paper's table layout.

Runs are grouped by condition (task, disturbance, planner); per group: Success (k/n), Max
Time and Avg. Time (mean +- std over runs of each run's max / average cycle time [s]) and
Total Length (mean +- std of the path length [m]), with the paper's figures beside ours
where the condition matches one of its tables. Replays of recorded bags (``env: replay``)
form their own table in the layout of the paper's Table V (per task: Max Time, Avg. Time,
Success). Written to ``DIR/report.md`` and
``DIR/report.csv`` (one row per condition) and returned for printing, with the figures of
:mod:`goc_framework.experiments.plots` written beside them as PNG files.

A job that failed (``status: "error"`` in its ``metrics.json``) counts as a run that did
not succeed, is left out of the time and length statistics, and is counted in ``errors``.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from goc_framework.errors import GocError
from goc_framework.experiments.paper_results import paper_row

FIELDS = (
    "task",
    "disturbance",
    "planner",
    "runs",
    "success",
    "max_time_mean",
    "max_time_std",
    "avg_time_mean",
    "avg_time_std",
    "length_mean",
    "length_std",
    "paper_table",
    "paper_success",
    "paper_max_time",
    "paper_avg_time",
    "paper_length",
    "errors",
)


def load_run_dirs(root: Path) -> list[tuple[Path, dict[str, Any]]]:
    """Every readable ``metrics.json`` below ``root`` with its run directory.

    Unreadable files (and files that are not a JSON object) are skipped.

    Raises:
        GocError: ``root`` is missing or holds no runs.
    """
    if not root.is_dir():
        raise GocError(f"{root}: no such directory")
    runs = []
    for path in sorted(root.rglob("metrics.json")):
        try:
            metrics = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if isinstance(metrics, dict):
            runs.append((path.parent, metrics))
    if not runs:
        raise GocError(f"{root}: no metrics.json below it (run a sweep into it first)")
    return runs


def load_runs(root: Path) -> list[dict[str, Any]]:
    """Every readable ``metrics.json`` below ``root`` (see :func:`load_run_dirs`)."""
    return [metrics for _, metrics in load_run_dirs(root)]


def _key(run: dict[str, Any]) -> tuple[str, str, str]:
    cfg = run.get("config", {})
    return run.get("task", "?"), cfg.get("disturbance", "none"), cfg.get("planner", "goc_mpc")


def _pm(values: Sequence[float]) -> tuple[float, float]:
    x = np.asarray(values, float)
    if not x.size:
        return float("nan"), float("nan")
    return float(x.mean()), float(x.std())


def _fmt(pair: Any) -> str:
    if pair is None:
        return ""
    if np.isnan(pair[0]):
        return "-"
    return f"{pair[0]:.3g} +- {pair[1]:.3g}"


def _success(runs: Sequence[dict[str, Any]], errors: int) -> str:
    text = f"{sum(bool(r.get('success')) for r in runs)}/{len(runs)}"
    return text + (f" ({errors} failed to run)" if errors else "")


def is_replay(run: dict[str, Any]) -> bool:
    """Whether a run replayed a recorded bag (Table V) rather than acting in a world."""
    return run.get("config", {}).get("env") == "replay"


def aggregate(runs: Sequence[dict[str, Any]], replay: bool = False) -> list[dict[str, Any]]:
    """One row per condition (``replay``: rows of replayed bags, matched to Table V)."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in runs:
        groups.setdefault(_key(r), []).append(r)
    rows = []
    for (task, dist, planner), rs in sorted(groups.items()):
        ran = [r for r in rs if r.get("status", "ok") != "error"]
        errors = len(rs) - len(ran)
        mt, avg, length = (
            _pm([r[k] for r in ran]) for k in ("max_cycle_s", "avg_cycle_s", "total_path_length_m")
        )
        paper = paper_row(task, dist, planner, replay)
        table, pr = paper if paper else ("", {})
        rows.append(
            {
                "task": task,
                "disturbance": dist,
                "planner": planner,
                "runs": len(rs),
                "success": _success(rs, errors),
                "max_time_mean": mt[0],
                "max_time_std": mt[1],
                "avg_time_mean": avg[0],
                "avg_time_std": avg[1],
                "length_mean": length[0],
                "length_std": length[1],
                "paper_table": table,
                "paper_success": pr.get("success", ""),
                "paper_max_time": _fmt(pr.get("max_time")),
                "paper_avg_time": _fmt(pr.get("avg_time")),
                "paper_length": _fmt(pr.get("length")),
                "errors": errors,
            }
        )
    return rows


def markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The paper's layout: one line per condition, ours then the paper's figures."""
    head = (
        "| task | disturbance | planner | Success | Max Time (s) | Avg. Time (s) "
        "| Total Length (m) | paper | paper Success | paper Max Time | paper Avg. Time "
        "| paper Length |"
    )
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        lines.append(
            "| "
            + " | ".join(
                [
                    r["task"],
                    r["disturbance"],
                    r["planner"],
                    r["success"],
                    _fmt((r["max_time_mean"], r["max_time_std"])),
                    _fmt((r["avg_time_mean"], r["avg_time_std"])),
                    _fmt((r["length_mean"], r["length_std"])),
                    r["paper_table"] or "-",
                    r["paper_success"],
                    r["paper_max_time"],
                    r["paper_avg_time"],
                    r["paper_length"],
                ]
            )
            + " |"
        )
    return "\n".join(lines) + "\n"


def replay_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The paper's Table V layout: per task, Max Time, Avg. Time, Success; then the paper's."""
    lines = [
        "",
        "## Replayed recordings (Table V)",
        "",
        "| task | runs | Max Time (s) | Avg. Time (s) | Success | paper Max Time "
        "| paper Avg. Time | paper Success |",
        "|" + "---|" * 8,
    ]
    for r in rows:
        cells = [
            r["task"],
            str(r["runs"]),
            _fmt((r["max_time_mean"], r["max_time_std"])),
            _fmt((r["avg_time_mean"], r["avg_time_std"])),
            r["success"],
            r["paper_max_time"] or "-",
            r["paper_avg_time"] or "-",
            r["paper_success"] or "-",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def figures(pngs: Sequence[Path], root: Path) -> str:
    """A Markdown section showing the PNG files (paths relative to ``root``)."""
    if not pngs:
        return ""
    lines = ["", "## Figures", ""]
    lines += [f"![{p.stem}]({p.relative_to(root).as_posix()})" for p in pngs]
    return "\n".join(lines) + "\n"


def report(root: Path) -> str:
    """Aggregate ``root``, write ``report.md``, ``report.csv`` and the figures into it.

    Returns:
        The text of ``report.md``: the table, then links to the figures.
    """
    from goc_framework.experiments.plots import write_plots

    runs = load_run_dirs(root)
    live = [m for _, m in runs if not is_replay(m)]
    replays = [m for _, m in runs if is_replay(m)]
    rows, replay_rows = aggregate(live), aggregate(replays, replay=True)
    text = markdown(rows) if live else ""
    text += replay_markdown(replay_rows) if replays else ""
    text += figures(write_plots(root, runs), root)
    rows += replay_rows
    (root / "report.md").write_text(text)
    with (root / "report.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    return text

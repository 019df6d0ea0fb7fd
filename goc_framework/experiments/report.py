"""``goc report DIR``: a sweep's ``metrics.json`` files in the paper's table layout.

Runs are grouped by condition (task, disturbance, planner); per group: Success (k/n), Max
Time and Avg. Time (mean +- std over runs of each run's max / average cycle wall time [s]),
Max CPU and Avg. CPU (the same of the planner thread's CPU time [s]) and Total Length
(mean +- std of the path length [m]), with the paper's figures beside ours where the
condition matches one of its tables. A section "Cycle times" gives, per condition, the
mean +- std over runs of each run's p50, p95, p99 and max cycle time, wall and CPU. A
figure a run's ``metrics.json`` lacks (one written before CPU accounting has no CPU
times and no wall percentiles) is left out of its mean; ``-`` where no run has it.
Replays of recorded bags (``env: replay``) form their own table in the layout of the
paper's Table V (per task: Max Time, Avg. Time, Success). Written to ``DIR/report.md`` and
``DIR/report.csv`` (one row per condition) and returned for printing, with the figures of
:mod:`goc_framework.experiments.plots` written beside them as PNG files, and
``DIR/report.html``: the same tables, the figures embedded, and one row per run with links
to its video and recording (:mod:`goc_framework.experiments.report_html`).

A job that failed (``status: "error"`` in its ``metrics.json``) counts as a run that did
not succeed, is left out of the time and length statistics, and is counted in ``errors``.

A ``metrics.json`` that cannot be read (not a regular file, larger than
:data:`MAX_METRICS_BYTES`, not UTF-8, not JSON, not an object, or without the figures the
report needs: :func:`metrics_problems`) is left out of the tables and the figures and
listed, with the reason, at the end of ``report.md`` (:func:`unreadable_markdown`;
``goc report`` also writes each on stderr); the report goes on with the readable runs. So
is a run whose ``cycles.csv`` is not a regular file or is too large
(:func:`cycles_problem`), and a directory that cannot be searched (no permission, or more
than :data:`MAX_DIR_DEPTH` levels deep: :func:`find_metrics`). Nothing read blocks (a FIFO
is refused unopened for reading) or is read beyond its limit
(:mod:`goc_framework.experiments.safe_io`).
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from goc_framework.errors import GocError
from goc_framework.experiments.paper_results import paper_row
from goc_framework.experiments.safe_io import (
    MAX_CYCLES_BYTES,
    MAX_METRICS_BYTES,
    FileReadError,
    load_json,
    open_regular,
    size_text,
)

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
    "max_cpu_mean",
    "max_cpu_std",
    "avg_cpu_mean",
    "avg_cpu_std",
    "p50_time_mean",
    "p50_time_std",
    "p95_time_mean",
    "p95_time_std",
    "p99_time_mean",
    "p99_time_std",
    "p50_cpu_mean",
    "p50_cpu_std",
    "p95_cpu_mean",
    "p95_cpu_std",
    "p99_cpu_mean",
    "p99_cpu_std",
    "cpu_runs",
)
"""The columns of ``report.csv``; those since CPU accounting come after the older ones."""


Run = tuple[Path, dict[str, Any]]
"""A run directory and its ``metrics.json``."""
FIGURES = ("max_cycle_s", "avg_cycle_s", "total_path_length_m")
"""The numbers every run that ran to its end needs (a failed job has none)."""
LABELS = ("planner", "disturbance", "env")
OPTIONAL_FIGURES = {
    "max_cpu": "max_cycle_cpu_s",
    "avg_cpu": "avg_cycle_cpu_s",
    **{f"p{p}_time": f"p{p}_cycle_s" for p in (50, 95, 99)},
    **{f"p{p}_cpu": f"p{p}_cycle_cpu_s" for p in (50, 95, 99)},
}
"""Report column stem -> the ``metrics.json`` key of figures older runs may lack [s]."""
"""The keys of a run's ``config`` that the report reads (strings when present)."""
MAX_JSON_DEPTH = 64
"""The deepest nesting of arrays and objects in a ``metrics.json`` the report parses."""
MAX_DIR_DEPTH = 100
"""How many directory levels below the sweep directory the report searches."""


@dataclass(frozen=True)
class Unreadable:
    """A ``metrics.json`` left out of the report (or a run's ``cycles.csv``, or a directory).

    Attributes:
        path: The file (``cycles.csv`` when that is what cannot be read; a directory that
            could not be searched).
        reason: Why it cannot be used (``not JSON (...)``, ``max_cycle_s missing``, ...).
    """

    path: Path
    reason: str


@dataclass(frozen=True)
class Scan:
    """The ``metrics.json`` files below a sweep directory.

    Attributes:
        runs: The readable ones, with their run directories, in path order.
        unreadable: The others, with the reason, in path order.
    """

    runs: list[Run]
    unreadable: list[Unreadable]


@dataclass(frozen=True)
class Report:
    """What :func:`build_report` wrote.

    Attributes:
        text: The text of ``report.md``.
        unreadable: The ``metrics.json`` files it left out.
        written: The files it wrote (``report.md``, ``report.csv``, ``report.html``, the
            figures).
    """

    text: str
    unreadable: list[Unreadable]
    written: tuple[Path, ...] = ()


def _kind(value: Any) -> str:
    """A JSON value's kind for a message: ``a string``, ``a list``, ``null``, ..."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int | float):
        return "a number"
    names: dict[type, str] = {str: "a string", list: "a list", dict: "an object"}
    return names.get(type(value), type(value).__name__)


def _string_problem(data: dict[str, Any], key: str, where: str = "") -> list[str]:
    """``[]`` when ``data[key]`` is absent or a string, else the problem."""
    if key in data and not isinstance(data[key], str):
        return [f"{where}{key} is {_kind(data[key])}, not a string"]
    return []


def _number_problem(data: dict[str, Any], key: str, required: bool) -> list[str]:
    """``[]`` when ``data[key]`` is a finite number >= 0 (or absent and not required)."""
    if key not in data:
        return [f"{key} missing"] if required else []
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        return [f"{key} is {_kind(value)}, not a number"]
    if not math.isfinite(value) or value < 0:
        return [f"{key} is {json.dumps(value)}, not a finite number >= 0"]
    return []


def metrics_problems(metrics: Any) -> list[str]:
    """Why a parsed ``metrics.json`` cannot be reported (``[]``: it can).

    A run needs ``task`` (a string); ``config`` (when present) must be a mapping whose
    ``planner``, ``disturbance`` and ``env`` are strings, ``status`` a string, ``success``
    true or false; a run that ran to its end (``status`` not ``"error"``) needs
    ``max_cycle_s``, ``avg_cycle_s`` and ``total_path_length_m``, and ``makespan_s`` when
    present, as finite numbers >= 0.

    Args:
        metrics: The file's JSON value.

    Returns:
        One phrase per problem (``config is a string, not a mapping``).
    """
    if not isinstance(metrics, dict):
        return [f"not a JSON object ({_kind(metrics)})"]
    problems = ["task missing"] if "task" not in metrics else _string_problem(metrics, "task")
    cfg = metrics.get("config", {})
    if isinstance(cfg, dict):
        for key in LABELS:
            problems += _string_problem(cfg, key, "config.")
    else:
        problems.append(f"config is {_kind(cfg)}, not a mapping")
    problems += _string_problem(metrics, "status")
    if "success" in metrics and not isinstance(metrics["success"], bool):
        problems.append(f"success is {_kind(metrics['success'])}, not true or false")
    if metrics.get("status", "ok") != "error":
        for key in FIGURES:
            problems += _number_problem(metrics, key, required=True)
    problems += _number_problem(metrics, "makespan_s", required=False)
    return problems


def read_metrics(path: Path) -> dict[str, Any]:
    """A ``metrics.json`` the report can use (see :func:`metrics_problems`).

    Read with :func:`~goc_framework.experiments.safe_io.load_json`: a regular file (a FIFO,
    a device or a symlink to one is refused without blocking) of at most
    :data:`MAX_METRICS_BYTES`, JSON nested at most :data:`MAX_JSON_DEPTH` deep.

    Raises:
        GocError: Its reason (without the path): unreadable, not a regular file, too large,
            not UTF-8, not JSON, or incomplete.
    """
    try:
        metrics = load_json(path, MAX_METRICS_BYTES, MAX_JSON_DEPTH, "a run's metrics.json")
    except FileReadError as exc:
        raise GocError(exc.reason) from None
    problems = metrics_problems(metrics)
    if problems:
        raise GocError("; ".join(problems))
    return metrics


def cycles_problem(run_dir: Path) -> str | None:
    """Why the run's ``cycles.csv`` (when it has one) cannot be read, else ``None``.

    Only what would block or exhaust memory is checked here (not a regular file, larger
    than :data:`MAX_CYCLES_BYTES`): malformed rows are left to the figures, which go on
    without the run's cycles.
    """
    path = run_dir / "cycles.csv"
    if not os.path.lexists(path):
        return None
    try:
        fd = open_regular(path)
    except FileReadError as exc:
        return exc.reason
    try:
        size = os.fstat(fd).st_size
    finally:
        os.close(fd)
    if size > MAX_CYCLES_BYTES:
        return (
            f"{size_text(size)}, larger than {size_text(MAX_CYCLES_BYTES)}, the limit of "
            "a run's cycles.csv"
        )
    return None


def find_metrics(root: Path) -> tuple[list[Path], list[Unreadable]]:
    """Every ``metrics.json`` below ``root`` (iteratively, at most :data:`MAX_DIR_DEPTH` deep).

    Symlinked directories are not entered (a link may lead back up: a loop); an entry
    named ``metrics.json`` that is not a regular file is returned (and refused when read).

    Returns:
        The files found, sorted, and the directories that could not be searched (one that
        cannot be listed, e.g. without permission; one at :data:`MAX_DIR_DEPTH` levels
        below ``root`` that holds directories), sorted.
    """
    found: list[Path] = []
    skipped: list[Unreadable] = []
    stack: list[tuple[Path, int]] = [(root, 0)]
    while stack:
        folder, depth = stack.pop()
        try:
            with os.scandir(folder) as entries:
                listed = list(entries)
        except OSError as exc:
            reason = exc.strerror or str(exc)
            skipped.append(Unreadable(folder, f"directory cannot be read ({reason}); not searched"))
            continue
        subdirs = []
        for entry in listed:
            if entry.name == "metrics.json":
                found.append(Path(entry.path))
            try:
                if entry.is_dir(follow_symlinks=False):
                    subdirs.append(Path(entry.path))
            except OSError:
                continue
        if subdirs and depth >= MAX_DIR_DEPTH:
            skipped.append(
                Unreadable(
                    folder,
                    f"{depth} directory levels below {root}, the limit of goc report "
                    f"(MAX_DIR_DEPTH = {MAX_DIR_DEPTH}); its subdirectories are not searched",
                )
            )
            continue
        stack += [(d, depth + 1) for d in subdirs]
    return sorted(found), sorted(skipped, key=lambda u: u.path)


def scan_runs(root: Path) -> Scan:
    """Every ``metrics.json`` below ``root``: the readable ones and the others.

    A run whose ``cycles.csv`` would block or exhaust memory (:func:`cycles_problem`) is
    left out and listed with that file; so is a directory that cannot be searched
    (:func:`find_metrics`).

    Raises:
        GocError: ``root`` is missing or not a directory, holds no ``metrics.json``, or
            holds no readable one (the message lists each with its reason).
    """
    if not root.exists():
        raise GocError(f"{root}: no such directory")
    if not root.is_dir():
        raise GocError(f"{root}: not a directory (give a sweep directory)")
    runs, unreadable = [], []
    paths, skipped = find_metrics(root)
    for path in paths:
        try:
            metrics = read_metrics(path)
        except GocError as exc:
            unreadable.append(Unreadable(path, " ".join(str(exc).split())))
            continue
        problem = cycles_problem(path.parent)
        if problem:
            unreadable.append(Unreadable(path.parent / "cycles.csv", problem))
        else:
            runs.append((path.parent, metrics))
    unreadable = sorted(unreadable + skipped, key=lambda u: u.path)
    if not runs and not unreadable:
        raise GocError(f"{root}: no metrics.json below it (run a sweep into it first)")
    if not runs:
        listed = "; ".join(f"{u.path}: {u.reason}" for u in unreadable)
        raise GocError(f"{root}: no readable metrics.json below it: {listed}")
    return Scan(runs, unreadable)


def load_run_dirs(root: Path) -> list[Run]:
    """Every readable ``metrics.json`` below ``root`` with its run directory.

    Unreadable files are left out (:func:`scan_runs` lists them).

    Raises:
        GocError: ``root`` is missing or holds no readable runs.
    """
    return scan_runs(root).runs


def load_runs(root: Path) -> list[dict[str, Any]]:
    """Every readable ``metrics.json`` below ``root`` (see :func:`load_run_dirs`)."""
    return [metrics for _, metrics in load_run_dirs(root)]


def _key(run: dict[str, Any]) -> tuple[str, str, str]:
    cfg = run.get("config", {})
    return run.get("task", "?"), cfg.get("disturbance", "none"), cfg.get("planner", "goc_mpc")


def _figure(run: dict[str, Any], key: str) -> float | None:
    """``run[key]`` when it is a finite number >= 0, else ``None`` (absent or unusable)."""
    value = run.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) and value >= 0 else None


def _optional(ran: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Mean and std over the runs that have it of each :data:`OPTIONAL_FIGURES` figure.

    Returns:
        ``<stem>_mean`` and ``<stem>_std`` [s] (NaN when no run has the figure) and
        ``cpu_runs``, the runs with an average CPU time.
    """
    out: dict[str, Any] = {}
    for stem, key in OPTIONAL_FIGURES.items():
        values = [v for v in (_figure(r, key) for r in ran) if v is not None]
        out[f"{stem}_mean"], out[f"{stem}_std"] = _pm(values)
    out["cpu_runs"] = sum(_figure(r, "avg_cycle_cpu_s") is not None for r in ran)
    return out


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
                **_optional(ran),
            }
        )
    return rows


def _pair(row: dict[str, Any], stem: str) -> str:
    """``mean +- std`` of a row's ``<stem>_mean`` and ``<stem>_std`` (``-`` when NaN)."""
    return _fmt((row[f"{stem}_mean"], row[f"{stem}_std"]))


def markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The paper's layout: one line per condition, ours then the paper's figures."""
    head = (
        "| task | disturbance | planner | Success | Max Time (s) | Avg. Time (s) "
        "| Max CPU (s) | Avg. CPU (s) | Total Length (m) | paper | paper Success "
        "| paper Max Time | paper Avg. Time | paper Length |"
    )
    lines = [head, "|" + "---|" * 14]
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
                    _pair(r, "max_cpu"),
                    _pair(r, "avg_cpu"),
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
        "| task | runs | Max Time (s) | Avg. Time (s) | Max CPU (s) | Avg. CPU (s) | Success "
        "| paper Max Time | paper Avg. Time | paper Success |",
        "|" + "---|" * 10,
    ]
    for r in rows:
        cells = [
            r["task"],
            str(r["runs"]),
            _fmt((r["max_time_mean"], r["max_time_std"])),
            _fmt((r["avg_time_mean"], r["avg_time_std"])),
            _pair(r, "max_cpu"),
            _pair(r, "avg_cpu"),
            r["success"],
            r["paper_max_time"] or "-",
            r["paper_avg_time"] or "-",
            r["paper_success"] or "-",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def cycle_markdown(rows: Sequence[dict[str, Any]], replay_rows: Sequence[dict[str, Any]]) -> str:
    """Per condition, the percentiles and maximum of the cycle times, wall and CPU.

    Each cell is the mean +- std over runs of each run's figure [s]; ``CPU runs`` counts the
    runs with CPU times (runs written before CPU accounting have none; ``-`` cells).
    """
    stats = ("p50", "p95", "p99", "max")
    lines = [
        "",
        "## Cycle times",
        "",
        "Mean +- std over runs of each run's cycle-time figure [s]: wall time, then the "
        "planner thread's CPU time.",
        "",
        "| task | disturbance | planner | source | runs | CPU runs "
        + "".join(f"| {s} (s) " for s in stats)
        + "".join(f"| CPU {s} (s) " for s in stats)
        + "|",
        "|" + "---|" * 14,
    ]
    for source, group in (("live", rows), ("replay", replay_rows)):
        for r in group:
            ran = r["runs"] - r["errors"]
            cells = [
                r["task"],
                r["disturbance"],
                r["planner"],
                source,
                str(ran),
                str(r["cpu_runs"]),
            ]
            cells += [_pair(r, f"{s}_time") for s in stats]
            cells += [_pair(r, f"{s}_cpu") for s in stats]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def figures(pngs: Sequence[Path], root: Path) -> str:
    """A Markdown section showing the PNG files (paths relative to ``root``)."""
    if not pngs:
        return ""
    lines = ["", "## Figures", ""]
    lines += [f"![{p.stem}]({p.relative_to(root).as_posix()})" for p in pngs]
    return "\n".join(lines) + "\n"


def unreadable_markdown(unreadable: Sequence[Unreadable], root: Path) -> str:
    """A Markdown section listing the ``metrics.json`` files left out, with the reasons."""
    if not unreadable:
        return ""
    lines = ["", "## Unreadable runs (left out)", ""]
    lines += [f"- `{u.path.relative_to(root).as_posix()}`: {u.reason}" for u in unreadable]
    return "\n".join(lines) + "\n"


def build_report(root: Path) -> Report:
    """Aggregate ``root``, write ``report.md``, ``report.csv`` and the figures into it.

    Returns:
        The text of ``report.md`` (the tables, the unreadable files, links to the
        figures) and the ``metrics.json`` files left out.

    Raises:
        GocError: ``root`` holds no readable run (:func:`scan_runs`), or the report
            cannot be written into it.
    """
    scan = scan_runs(root)
    try:
        text, written = _write(root, scan)
    except OSError as exc:
        raise GocError(f"{root}: cannot write the report ({exc})") from None
    return Report(text, scan.unreadable, written)


def _write(root: Path, scan: Scan) -> tuple[str, tuple[Path, ...]]:
    from goc_framework.experiments.plots import write_plots
    from goc_framework.experiments.report_html import write_html

    runs = scan.runs
    live = [m for _, m in runs if not is_replay(m)]
    replays = [m for _, m in runs if is_replay(m)]
    rows, replay_rows = aggregate(live), aggregate(replays, replay=True)
    text = markdown(rows) if live else ""
    text += replay_markdown(replay_rows) if replays else ""
    text += cycle_markdown(rows, replay_rows)
    text += unreadable_markdown(scan.unreadable, root)
    pngs = write_plots(root, runs)
    text += figures(pngs, root)
    write_html(root, runs, rows, replay_rows, pngs, scan.unreadable)
    rows += replay_rows
    (root / "report.md").write_text(text)
    write_csv(root / "report.csv", rows)
    files = ("report.md", "report.csv", "report.html")
    return text, (*(root / f for f in files), *pngs)


FORMULA_START = ("=", "+", "-", "@", "\t", "\r")
"""First characters that make a spreadsheet evaluate a cell (OWASP's CSV injection list)."""


def csv_cell(value: Any) -> Any:
    """``value`` as a ``report.csv`` cell no spreadsheet evaluates as a formula.

    A text starting with ``=``, ``+``, ``-``, ``@``, a tab or a carriage return gets a
    leading ``'`` (the OWASP rule for CSV injection: ``=HYPERLINK("x")`` is written as
    ``'=HYPERLINK("x")``), unless it is a plain finite number (``-0.5``, ``+1e-3``: what
    :func:`float` parses, without spaces or ``_``), which stays as it is. Numbers and other
    values that are not text are returned unchanged (the csv module writes them).
    """
    if not isinstance(value, str) or not value.startswith(FORMULA_START):
        return value
    try:
        number = float(value)
    except ValueError:
        number = math.nan
    plain = math.isfinite(number) and not any(c.isspace() or c == "_" for c in value)
    return value if plain else "'" + value


def write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """``report.csv``: a header of :data:`FIELDS`, then one row per condition (UTF-8).

    Every cell goes through :func:`csv_cell`: task, planner and disturbance names come
    from the runs' files, and a cell a spreadsheet would evaluate (``=``, ``+``, ``-``,
    ``@``, tab or carriage return first) is written with a leading ``'``; plain numbers,
    negative ones included, are written as numbers.
    """
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows({k: csv_cell(v) for k, v in row.items()} for row in rows)


def report(root: Path) -> str:
    """Aggregate ``root``, write ``report.md``, ``report.csv`` and the figures into it.

    Returns:
        The text of ``report.md`` (see :func:`build_report`).
    """
    return build_report(root).text

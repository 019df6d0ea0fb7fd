"""``report.html``: a sweep's report as one self-contained page.

The page holds the tables of ``report.md`` (per condition with the paper's figures beside
ours, the replays' Table V, and "Cycle times": the percentiles of the cycle times, wall and
CPU), the figures and the graph picture (PNG files embedded as ``data:`` URIs, so the page
is one file that can be mailed or opened anywhere), and one row per run: failed runs first
with their reason, each with links to its run directory, its video (``video.mp4``) and its
Rerun recording (``run.rrd``, with the ``goc view`` command that opens it) where the run has
them.
Links are relative to the report, so they work where the sweep directory is copied whole.
Everything from the runs' files is HTML-escaped; a command shown (:func:`command`) has each
argument shell-quoted first, so that copying it runs just that command.
"""

from __future__ import annotations

import base64
import html
import math
import shlex
from collections.abc import Sequence
from pathlib import Path
from typing import Any

FILE_NAME = "report.html"
"""The page's name in the sweep directory."""
VIDEO = "video.mp4"
"""A run's video (``video=true``)."""
RECORDING = "run.rrd"
"""A run's Rerun recording (``viz=rerun``)."""

STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.5em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; text-align: left; }
th { background: #f0f0f0; }
tr.failed td { background: #fde8e8; }
tr.ok td.status { color: #14632b; }
tr.failed td.status { color: #9b1c1c; font-weight: bold; }
img { max-width: 48%; margin: 0.5em; border: 1px solid #ddd; }
code { background: #f4f4f4; padding: 0 0.2em; }
"""

CONDITION_COLUMNS = (
    ("task", "task"),
    ("disturbance", "disturbance"),
    ("planner", "planner"),
    ("success", "Success"),
    ("max_time", "Max Time (s)"),
    ("avg_time", "Avg. Time (s)"),
    ("max_cpu", "Max CPU (s)"),
    ("avg_cpu", "Avg. CPU (s)"),
    ("length", "Total Length (m)"),
    ("paper_table", "paper"),
    ("paper_success", "paper Success"),
    ("paper_max_time", "paper Max Time"),
    ("paper_avg_time", "paper Avg. Time"),
    ("paper_length", "paper Length"),
)
"""Columns of the per-condition table: row key (or ``<stem>`` of a mean/std pair), heading
(those of ``report.md``'s table, :func:`goc_framework.experiments.report.markdown`)."""
CYCLE_STATS = ("p50", "p95", "p99", "max")
"""The cycle-time figures of the "Cycle times" table, wall then CPU (``report.md``'s)."""


def _esc(value: Any) -> str:
    return html.escape(str(value), quote=True)


def command(*args: Any) -> str:
    """A shell command line of ``args``, each quoted with :func:`shlex.quote` (not escaped).

    ``command("goc", "view", "x; touch pwned")`` is ``goc view 'x; touch pwned'``:
    ``shlex.split`` of it gives back the arguments. HTML-escape it to show it.
    """
    return " ".join(shlex.quote(str(a)) for a in args)


def _pm(row: dict[str, Any], stem: str) -> str:
    mean, std = row.get(f"{stem}_mean"), row.get(f"{stem}_std")
    if not isinstance(mean, int | float) or math.isnan(mean):
        return "-"
    return f"{mean:.3g} &plusmn; {std:.3g}"


def _cell(row: dict[str, Any], key: str) -> str:
    if f"{key}_mean" in row:
        return _pm(row, key)
    return _esc(row.get(key, "")) or "-"


def condition_table(rows: Sequence[dict[str, Any]], title: str) -> str:
    """One table row per condition (the rows of ``report.aggregate``)."""
    if not rows:
        return ""
    head = "".join(f"<th>{_esc(h)}</th>" for _, h in CONDITION_COLUMNS)
    body = "".join(
        "<tr>" + "".join(f"<td>{_cell(r, k)}</td>" for k, _ in CONDITION_COLUMNS) + "</tr>"
        for r in rows
    )
    return f"<h2>{_esc(title)}</h2>\n<table><tr>{head}</tr>\n{body}</table>\n"


def cycle_table(rows: Sequence[dict[str, Any]], replay_rows: Sequence[dict[str, Any]]) -> str:
    """The "Cycle times" table of ``report.md`` (``report.cycle_markdown``), in HTML.

    Per condition, live runs then replays, the mean +- std over runs of each run's p50,
    p95, p99 and max cycle time [s], wall then CPU; ``runs`` counts the runs that ran,
    ``CPU runs`` those with CPU times (``-`` where no run has a figure).
    """
    if not rows and not replay_rows:
        return ""
    heads = ["task", "disturbance", "planner", "source", "runs", "CPU runs"]
    heads += [f"{s} (s)" for s in CYCLE_STATS] + [f"CPU {s} (s)" for s in CYCLE_STATS]
    head = "".join(f"<th>{_esc(h)}</th>" for h in heads)
    body = []
    for source, group in (("live", rows), ("replay", replay_rows)):
        for r in group:
            ran = r.get("runs", 0) - r.get("errors", 0)
            cells = [_esc(c) for c in (r["task"], r["disturbance"], r["planner"], source)]
            cells += [_esc(ran), _esc(r.get("cpu_runs", 0))]
            cells += [_pm(r, f"{s}_time") for s in CYCLE_STATS]
            cells += [_pm(r, f"{s}_cpu") for s in CYCLE_STATS]
            body.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    return (
        "<h2>Cycle times</h2>\n<p>Mean &plusmn; std over runs of each run's cycle-time figure "
        "[s]: wall time, then the planner thread's CPU time.</p>\n"
        f"<table><tr>{head}</tr>\n" + "\n".join(body) + "</table>\n"
    )


def _number(metrics: dict[str, Any], key: str, scale: float = 1.0, fmt: str = ".3g") -> str:
    value = metrics.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return "-"
    return format(value * scale, fmt)


def _failed(metrics: dict[str, Any]) -> bool:
    return metrics.get("status") == "error" or not metrics.get("success")


def run_order(runs: Sequence[tuple[Path, dict[str, Any]]]) -> list[tuple[Path, dict[str, Any]]]:
    """Failed runs (errors included) first, then the others; each part in path order."""
    return sorted(runs, key=lambda r: (not _failed(r[1]), str(r[0])))


def _links(run_dir: Path, root: Path) -> str:
    rel = run_dir.relative_to(root).as_posix() or "."
    parts = [f'<a href="{_esc(rel)}/">dir</a>']
    if (run_dir / VIDEO).is_file():
        parts.append(f'<a href="{_esc(rel)}/{VIDEO}">video</a>')
    if (run_dir / RECORDING).is_file():
        parts.append(
            f'<a href="{_esc(rel)}/{RECORDING}">recording</a> '
            f"(<code>{_esc(command('goc', 'view', run_dir))}</code>)"
        )
    return " ".join(parts)


def run_table(runs: Sequence[tuple[Path, dict[str, Any]]], root: Path) -> str:
    """One row per run, failed runs first with their reason."""
    head = (
        "<tr><th>run</th><th>task</th><th>seed</th><th>planner</th><th>env</th>"
        "<th>disturbance</th><th>status</th><th>reason</th><th>cycles</th>"
        "<th>makespan (s)</th><th>avg. cycle (ms)</th><th>length (m)</th><th>files</th></tr>"
    )
    lines = [f"<h2>Runs ({len(runs)})</h2>", "<table>", head]
    for run_dir, m in run_order(runs):
        cfg = m.get("config", {}) if isinstance(m.get("config"), dict) else {}
        failed = _failed(m)
        if m.get("status") == "error":
            status = "error"
            reason = m.get("reason") or m.get("error", "")
        else:
            status = "failed" if failed else "success"
            reason = m.get("reason", "") if failed else ""
        rel = run_dir.relative_to(root).as_posix() or "."
        cells = [
            rel,
            m.get("task", "?"),
            m.get("seed", "-"),
            cfg.get("planner", "-"),
            cfg.get("env", "-"),
            cfg.get("disturbance", "-"),
        ]
        row = "".join(f"<td>{_esc(c)}</td>" for c in cells)
        row += f'<td class="status">{status}</td><td>{_esc(reason)}</td>'
        row += f"<td>{_esc(m.get('cycles', '-'))}</td>"
        row += f"<td>{_number(m, 'makespan_s', fmt='.2f')}</td>"
        row += f"<td>{_number(m, 'avg_cycle_s', 1e3, '.2f')}</td>"
        row += f"<td>{_number(m, 'total_path_length_m', fmt='.2f')}</td>"
        row += f"<td>{_links(run_dir, root)}</td>"
        lines.append(f'<tr class="{"failed" if failed else "ok"}">{row}</tr>')
    lines.append("</table>")
    return "\n".join(lines) + "\n"


def figures(pngs: Sequence[Path]) -> str:
    """The PNG figures embedded as ``data:`` URIs (the page needs no file beside it)."""
    if not pngs:
        return ""
    out = ["<h2>Figures</h2>"]
    for p in pngs:
        data = base64.b64encode(p.read_bytes()).decode("ascii")
        out.append(
            f'<img alt="{_esc(p.stem)}" title="{_esc(p.name)}" src="data:image/png;base64,{data}">'
        )
    return "\n".join(out) + "\n"


def unreadable(items: Sequence[Any], root: Path) -> str:
    """The ``metrics.json`` files left out, with the reasons."""
    if not items:
        return ""
    lis = "".join(
        f"<li><code>{_esc(u.path.relative_to(root).as_posix())}</code>: {_esc(u.reason)}</li>"
        for u in items
    )
    return f"<h2>Unreadable runs (left out)</h2><ul>{lis}</ul>\n"


def write_html(
    root: Path,
    runs: Sequence[tuple[Path, dict[str, Any]]],
    rows: Sequence[dict[str, Any]],
    replay_rows: Sequence[dict[str, Any]],
    pngs: Sequence[Path],
    left_out: Sequence[Any] = (),
) -> Path:
    """Write ``root/report.html``.

    Args:
        root: The sweep directory.
        runs: Every readable run (its directory and ``metrics.json``).
        rows: The per-condition rows of the live runs.
        replay_rows: Those of the replays.
        pngs: The figures (written into ``root`` by the report).
        left_out: The unreadable ``metrics.json`` files (:class:`~goc_framework.experiments.
            report.Unreadable`).

    Returns:
        The page's path.
    """
    failed = sum(_failed(m) for _, m in runs)
    body = [
        f"<h1>goc report: {_esc(root.name or root)}</h1>",
        f"<p>{len(runs)} runs, {len(runs) - failed} succeeded, {failed} failed "
        f"(from <code>{_esc(root)}</code>).</p>",
        condition_table(rows, "Per condition"),
        condition_table(replay_rows, "Replayed recordings (Table V)"),
        cycle_table(rows, replay_rows),
        run_table(runs, root),
        figures(pngs),
        unreadable(left_out, root),
    ]
    page = (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>goc report: {_esc(root.name or root)}</title><style>{STYLE}</style></head>\n"
        "<body>\n" + "".join(body) + "</body></html>\n"
    )
    out = root / FILE_NAME
    out.write_text(page, encoding="utf-8")
    return out

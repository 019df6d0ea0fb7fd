"""The figures of ``goc report DIR`` (matplotlib, Agg backend, PNG files in ``DIR``).

- ``cycle_times.png``: per condition, the distribution of the wall time of every cycle
  of every run (box plot over all cycles, log scale; from each run's ``cycles.csv``);
- ``path_lengths.png``: per condition, the total path length of each run, with a box;
- ``scalability.png``: the scalability grid (tasks ``multi_stacking_<N>x<M>``, Table IV)
  as heatmaps of success rate and average cycle time over objects N x agents M, one
  row per planner and disturbance (only when the sweep holds such tasks);
- ``graph_<run>.png``: the graph of constraints of one representative run (the
  successful run of median makespan of the first condition) halfway through it, nodes
  coloured by completion and by assigned agent (:mod:`goc_framework.experiments.graph_figure`).

Every text drawn (task, planner and disturbance names, node ids, titles) is drawn as the
literal string, never as mathtext or LaTeX (:func:`~goc_framework.experiments.graph_figure.
plain_text`); the graph's file name is bounded to :data:`NAME_MAX` bytes (:func:`file_name`).
"""

from __future__ import annotations

import csv
import functools
import hashlib
import io
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, ParamSpec, TypeVar

import numpy as np

from goc_framework.errors import GocError
from goc_framework.experiments.safe_io import MAX_CYCLES_BYTES, read_text

Run = tuple[Path, dict[str, Any]]
"""A run directory and its ``metrics.json``."""
SCALING_TASK = re.compile(r"multi_stacking_(\d+)x(\d+)$")
"""Task names of the scalability grid: N objects, M agents."""
NAME_MAX = 255
"""The longest file name [bytes] that common file systems take (ext4, XFS, Btrfs, APFS)."""
HASH_CHARS = 16
"""Hex digits of the SHA-256 that end a shortened file name."""

P = ParamSpec("P")
R = TypeVar("R")


def file_name(stem: str, suffix: str, limit: int = NAME_MAX) -> str:
    """``stem + suffix``, or where that is longer than ``limit`` bytes (UTF-8) a shortened one.

    The shortened name is the longest prefix of ``stem`` (whole characters) that fits,
    ``-``, then the first :data:`HASH_CHARS` hex digits of the SHA-256 of the whole stem,
    then ``suffix``: deterministic, and different stems give different names.
    """
    name = stem + suffix
    if len(name.encode("utf-8", "surrogateescape")) <= limit:
        return name
    raw = stem.encode("utf-8", "surrogateescape")  # a path's undecodable bytes, as on disk
    digest = hashlib.sha256(raw).hexdigest()[:HASH_CHARS]
    room = limit - len(f"-{digest}{suffix}".encode())
    return raw[: max(room, 0)].decode("utf-8", "ignore") + f"-{digest}{suffix}"


def _plain(draw: Callable[P, R]) -> Callable[P, R]:
    """``draw`` run inside :func:`~goc_framework.experiments.graph_figure.plain_text`."""

    @functools.wraps(draw)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        from goc_framework.experiments.graph_figure import plain_text

        with plain_text():
            return draw(*args, **kwargs)

    return wrapper


def condition(metrics: dict[str, Any]) -> tuple[str, str, str]:
    """``(task, disturbance, planner)`` of a run."""
    cfg = metrics.get("config", {})
    return (
        str(metrics.get("task", "?")),
        str(cfg.get("disturbance", "none")),
        str(cfg.get("planner", "goc_mpc")),
    )


def label(key: tuple[str, str, str]) -> str:
    """Axis label of a condition: task, planner and (when any) the disturbance."""
    task, dist, planner = key
    return f"{task}\n{planner}" + ("" if dist == "none" else f"\n{dist}")


def ok(metrics: dict[str, Any]) -> bool:
    """Whether a run ran to its end (failed jobs have ``status: "error"``)."""
    return metrics.get("status", "ok") != "error"


def by_condition(runs: Sequence[Run]) -> dict[tuple[str, str, str], list[Run]]:
    """Runs grouped by condition, in sorted order."""
    groups: dict[tuple[str, str, str], list[Run]] = {}
    for run in runs:
        groups.setdefault(condition(run[1]), []).append(run)
    return dict(sorted(groups.items()))


def cycle_times(run_dir: Path) -> np.ndarray:
    """Wall time of every cycle of a run [s] (``total_s`` of ``cycles.csv``).

    Empty when the run has no ``cycles.csv`` or it cannot be read (not a regular file,
    larger than :data:`~goc_framework.experiments.safe_io.MAX_CYCLES_BYTES`, not UTF-8, not
    CSV, a row without a number in ``total_s``); non-finite times are left out.
    """
    try:
        text = read_text(run_dir / "cycles.csv", MAX_CYCLES_BYTES, "a run's cycles.csv")
        rows = csv.DictReader(io.StringIO(text, newline=""))
        times = np.array([float(row["total_s"]) for row in rows])
    except (GocError, KeyError, ValueError, TypeError, csv.Error):
        return np.zeros(0)
    return times[np.isfinite(times)]


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, out: Path) -> Path:
    plt = _pyplot()
    try:
        fig.tight_layout()
        fig.savefig(out, dpi=100)
    finally:
        plt.close(fig)
    return out


def _box_figure(n: int) -> tuple[Any, Any]:
    plt = _pyplot()
    return plt.subplots(figsize=(max(6.0, 1.3 * n + 2), 4.8))


@_plain
def plot_cycle_times(groups: dict[tuple[str, str, str], list[Run]], out: Path) -> Path | None:
    """``cycle_times.png``: a box per condition over all cycles of its runs [ms].

    Returns:
        ``out``, or ``None`` when no run has cycles.
    """
    data = {k: np.concatenate([cycle_times(d) for d, _ in rs]) * 1e3 for k, rs in groups.items()}
    data = {k: v for k, v in data.items() if v.size}
    if not data:
        return None
    fig, ax = _box_figure(len(data))
    from matplotlib.ticker import LogFormatter, ScalarFormatter

    ax.boxplot(list(data.values()), whis=(5, 95), showfliers=True, flierprops={"markersize": 2})
    ticks = [f"{label(k)}\n({v.size} cycles)" for k, v in data.items()]
    ax.set_xticks(range(1, len(data) + 1), ticks, fontsize=8)
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(ScalarFormatter())
    # the log scale's own minor labels are mathtext, drawn literally here: plain numbers
    ax.yaxis.set_minor_formatter(LogFormatter(labelOnlyBase=False))
    ax.set_ylabel("cycle wall time [ms]")
    ax.set_title("Per-cycle time (whiskers: 5th-95th percentile)")
    ax.grid(axis="y", which="both", alpha=0.3)
    return _save(fig, out)


@_plain
def plot_path_lengths(groups: dict[tuple[str, str, str], list[Run]], out: Path) -> Path | None:
    """``path_lengths.png``: each run's total path length per condition, with a box.

    Returns:
        ``out``, or ``None`` when no run ran to its end.
    """
    data = {
        k: np.array([m["total_path_length_m"] for _, m in rs if ok(m)]) for k, rs in groups.items()
    }
    data = {k: v for k, v in data.items() if v.size}
    if not data:
        return None
    fig, ax = _box_figure(len(data))
    ax.boxplot(list(data.values()), showfliers=False)
    rng = np.random.default_rng(0)
    for i, v in enumerate(data.values(), start=1):
        ax.scatter(i + rng.uniform(-0.12, 0.12, v.size), v, s=14, alpha=0.7, zorder=3)
    ax.set_xticks(range(1, len(data) + 1), [label(k) for k in data], fontsize=8)
    ax.set_ylabel("total path length [m]")
    ax.set_title("Total gripper path length per run")
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, out)


def scaling_grid(runs: Sequence[Run]) -> dict[tuple[str, str], dict[tuple[int, int], list[Any]]]:
    """Runs of ``multi_stacking_<N>x<M>`` tasks by (planner, disturbance), then by (N, M)."""
    grid: dict[tuple[str, str], dict[tuple[int, int], list[Any]]] = {}
    for _, m in runs:
        match = SCALING_TASK.match(str(m.get("task", "")))
        if match:
            _, dist, planner = condition(m)
            cell = (int(match.group(1)), int(match.group(2)))
            grid.setdefault((planner, dist), {}).setdefault(cell, []).append(m)
    return dict(sorted(grid.items()))


@_plain
def plot_scalability(runs: Sequence[Run], out: Path) -> Path | None:
    """``scalability.png``: success rate and average cycle time over objects x agents.

    Returns:
        ``out``, or ``None`` when the sweep holds no ``multi_stacking_<N>x<M>`` task.
    """
    grid = scaling_grid(runs)
    if not grid:
        return None
    plt = _pyplot()
    fig, axes = plt.subplots(len(grid), 2, figsize=(11, 4.2 * len(grid)), squeeze=False)
    for row, ((planner, dist), cells) in zip(axes, grid.items(), strict=True):
        objects = sorted({n for n, _ in cells})
        agents = sorted({m for _, m in cells})
        success = np.full((len(agents), len(objects)), np.nan)
        avg_ms = np.full_like(success, np.nan)
        for (n, m), ms in cells.items():
            i, j = agents.index(m), objects.index(n)
            success[i, j] = np.mean([bool(x.get("success")) for x in ms])
            done = [x["avg_cycle_s"] for x in ms if ok(x)]
            avg_ms[i, j] = 1e3 * float(np.mean(done)) if done else np.nan
        where = f"{planner}" + ("" if dist == "none" else f", {dist}")
        _heatmap(row[0], success, objects, agents, "RdYlGn", (0.0, 1.0), "{:.0%}")
        row[0].set_title(f"Success rate ({where})")
        _heatmap(row[1], avg_ms, objects, agents, "viridis", None, "{:.1f} ms")
        row[1].set_title(f"Average cycle time [ms] ({where})")
    return _save(fig, out)


def _heatmap(
    ax: Any,
    values: np.ndarray,
    objects: list[int],
    agents: list[int],
    cmap: str,
    limits: tuple[float, float] | None,
    fmt: str,
) -> None:
    masked = np.ma.masked_invalid(values)
    lo, hi = limits if limits else (None, None)
    image = ax.imshow(masked, cmap=cmap, vmin=lo, vmax=hi, origin="lower", aspect="auto")
    ax.figure.colorbar(image, ax=ax)
    ax.set_xticks(range(len(objects)), [str(n) for n in objects])
    ax.set_yticks(range(len(agents)), [str(m) for m in agents])
    ax.set_xlabel("objects N")
    ax.set_ylabel("agents M")
    for i in range(len(agents)):
        for j in range(len(objects)):
            text = "-" if np.isnan(values[i, j]) else fmt.format(values[i, j])
            ax.text(j, i, text, ha="center", va="center", fontsize=9, color="black")


def representative(groups: dict[tuple[str, str, str], list[Run]]) -> Path | None:
    """The run directory of the first condition's successful run of median makespan.

    Falls back to its first run with a ``graph.json``; ``None`` when no run has one.
    """
    for rs in groups.values():
        drawable = [(d, m) for d, m in rs if (d / "graph.json").is_file()]
        good = sorted(
            ((m.get("makespan_s", 0.0), str(d), d) for d, m in drawable if m.get("success")),
        )
        if good:
            return good[len(good) // 2][2]
        if drawable:
            return drawable[0][0]
    return None


def plot_graph(root: Path, run_dir: Path) -> Path | None:
    """``graph_<run>.png`` in ``root``: the run's graph of constraints halfway through it.

    ``<run>`` is the run directory's path below ``root``, parts joined by ``_``; a name
    longer than :data:`NAME_MAX` bytes is shortened (:func:`file_name`).

    Returns:
        The PNG file, or ``None`` when the run's graph or cycles cannot be read (a
        malformed ``graph.json`` or ``cycles.csv`` included: the report goes on without it).
    """
    from goc_framework.experiments.graph_figure import draw_graph, load_graph, state_at_cycle

    try:
        graph = load_graph(run_dir)
        n = (graph.get("final") or {}).get("cycle", 0) + 1
        state = state_at_cycle(run_dir, n // 2)
    except GocError:
        return None
    name = "_".join(run_dir.relative_to(root).parts) if run_dir != root else run_dir.name
    return draw_graph(graph, state, root / file_name(f"graph_{name}", ".png"))


def write_plots(root: Path, runs: Sequence[Run]) -> list[Path]:
    """Every figure of the module docstring that the runs allow, written into ``root``.

    Args:
        root: The sweep directory.
        runs: Its runs (directory and ``metrics.json``).

    Returns:
        The PNG files written.
    """
    groups = by_condition(runs)
    written = [
        plot_cycle_times(groups, root / "cycle_times.png"),
        plot_path_lengths(groups, root / "path_lengths.png"),
        plot_scalability(runs, root / "scalability.png"),
    ]
    rep = representative(groups)
    if rep is not None:
        written.append(plot_graph(root, rep))
    return [p for p in written if p is not None]

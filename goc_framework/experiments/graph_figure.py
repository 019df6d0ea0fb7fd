"""A run's graph of constraints as a picture (like the paper's Fig. 2).

:func:`graph_record` is what ``goc run`` saves as ``graph.json`` in the run directory: the
graph's nodes (with who acts at each), its edges, and the final assignment and remaining
nodes. :func:`draw_graph` draws one state of it: columns are the depth of a node in the
DAG, rows its subtask (or static agent); each node is filled with the colour of the agent
that the assignment gives it (split into wedges where several agents meet), solid with a
black rim when complete, pale with a dashed rim while it remains. Hold edges (an object
carried along them) are solid arrows, other edges dashed.

:func:`load_graph` refuses a ``graph.json`` that is not such a record (:func:`graph_problem`)
and :func:`check_image_path` a file name matplotlib cannot write, each with a
:class:`~goc_framework.errors.GocError` naming the file.
"""

from __future__ import annotations

import contextlib
import csv
import io
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from goc_framework.errors import ConfigError, GocError
from goc_framework.experiments.safe_io import (
    MAX_CYCLES_BYTES,
    MAX_GRAPH_BYTES,
    FileReadError,
    load_json,
    read_text,
)
from goc_framework.interfaces.planner import CycleRecord
from goc_framework.model.graph import TaskGraph

RADIUS = 0.3
"""Node radius in layout units (one unit between columns and between rows)."""
MAX_GRAPH_DEPTH = 16
"""The deepest nesting of arrays and objects in a ``graph.json`` (a record is 4 deep)."""
NOT_WRITTEN = frozenset({"pgf"})
"""matplotlib formats left out of ``--out``: ``pgf`` needs a LaTeX installation."""


def graph_record(task: TaskGraph, records: Sequence[CycleRecord]) -> dict[str, Any]:
    """The ``graph.json`` of a run: structure plus final assignment and remaining nodes.

    Args:
        task: The task graph the run solved.
        records: The run's per-cycle records (the last one is the final state).

    Returns:
        ``{task, agents, subtasks, nodes: [{id, actors: [{kind, name}], gripper}],
        edges: [{source, target, hold}], final: {t, cycle, assign, remaining} | null}``.
    """
    last = records[-1] if records else None
    return {
        "task": task.name,
        "agents": [a.name for a in task.agents],
        "subtasks": list(task.subtasks),
        "nodes": [
            {
                "id": v,
                "actors": [{"kind": r.kind, "name": r.name} for r in task.nodes[v].actors],
                "gripper": task.nodes[v].gripper,
            }
            for v in task.order
        ],
        "edges": [
            {"source": e.source, "target": e.target, "hold": bool(e.held_keypoints)}
            for e in task.edges
        ],
        "final": None
        if last is None
        else {
            "t": float(last.t),
            "cycle": len(records) - 1,
            "assign": [int(a) for a in last.assign],
            "remaining": list(last.remaining),
        },
    }


def load_graph(run_dir: Path) -> dict[str, Any]:
    """``run_dir/graph.json``, checked to be a :func:`graph_record`.

    Raises:
        GocError: ``run_dir`` is not a directory, or has no readable ``graph.json`` (not
            UTF-8, not JSON, or not a graph record: the message names the entry).
    """
    if not run_dir.is_dir():
        raise GocError(f"{run_dir}: no such run directory")
    path = run_dir / "graph.json"
    try:
        graph = load_json(path, MAX_GRAPH_BYTES, MAX_GRAPH_DEPTH, "a run's graph.json")
    except FileReadError as exc:
        raise GocError(f"{path}: cannot read the run's graph ({exc.reason})") from None
    problem = graph_problem(graph)
    if problem:
        raise GocError(f"{path}: not a graph of a goc run: {problem}")
    return graph


def _kind(value: Any) -> str:
    """A JSON value's kind for a message: ``a string``, ``a list``, ``null``, ..."""
    names = {str: "a string", list: "a list", dict: "an object", bool: "a boolean"}
    if value is None:
        return "null"
    return names.get(type(value), "a number" if isinstance(value, int | float) else "?")


def _got(data: dict[str, Any], key: str) -> str:
    """What ``data`` holds at ``key``, for a message (``missing`` when nothing)."""
    return _kind(data[key]) if key in data else "missing"


def _list_problem(
    data: dict[str, Any], key: str, item: type | None = None, where: str = ""
) -> str | None:
    """``None`` when ``data[key]`` is a list (of ``item``: ``str`` or ``int``), else the problem."""
    value = data.get(key)
    if not isinstance(value, list):
        return f"{where}{key}: expected a list, got {_got(data, key)}"
    names = {str: "a string", int: "an integer"}
    for i, x in enumerate(value):
        if item is not None and (not isinstance(x, item) or isinstance(x, bool)):
            return f"{where}{key}[{i}]: expected {names.get(item, item.__name__)}, got {_kind(x)}"
    return None


def _string_problem(data: dict[str, Any], key: str, where: str) -> str | None:
    """``None`` when ``data[key]`` is a string, else the problem."""
    if isinstance(data.get(key), str):
        return None
    return f"{where}{key}: expected a string, got {_got(data, key)}"


def _node_problem(node: Any, where: str) -> str | None:
    """``None`` when ``node`` is ``{id: str, actors: [{kind: str, name: str}]}``."""
    if not isinstance(node, dict):
        return f"{where}: expected an object, got {_kind(node)}"
    problem = _string_problem(node, "id", f"{where}.") or _list_problem(
        node, "actors", where=f"{where}."
    )
    if problem:
        return problem
    for j, actor in enumerate(node["actors"]):
        if not isinstance(actor, dict):
            return f"{where}.actors[{j}]: expected an object, got {_kind(actor)}"
        problem = _string_problem(actor, "kind", f"{where}.actors[{j}].") or _string_problem(
            actor, "name", f"{where}.actors[{j}]."
        )
        if problem:
            return problem
    return None


def _edge_problem(edge: Any, where: str, order: dict[str, int]) -> str | None:
    """``None`` when ``edge`` joins two nodes in topological order, with a boolean ``hold``."""
    if not isinstance(edge, dict):
        return f"{where}: expected an object, got {_kind(edge)}"
    for key in ("source", "target"):
        if not isinstance(edge.get(key), str) or edge[key] not in order:
            return f"{where}.{key}: {edge.get(key)!r} is not a node"
    if not isinstance(edge.get("hold"), bool):
        return f"{where}.hold: expected true or false, got {_got(edge, 'hold')}"
    if order[edge["source"]] >= order[edge["target"]]:
        return f"{where}: runs from {edge['source']!r} back to {edge['target']!r}"
    return None


def state_problem(state: Any, where: str = "final") -> str | None:
    """``None`` when ``state`` is ``{t, cycle, assign, remaining}`` (see :func:`draw_graph`)."""
    if not isinstance(state, dict):
        return f"{where}: expected an object, got {_kind(state)}"
    t, cycle = state.get("t"), state.get("cycle")
    if isinstance(t, bool) or not isinstance(t, int | float):
        return f"{where}.t: expected a number, got {_got(state, 't')}"
    if isinstance(cycle, bool) or not isinstance(cycle, int):
        return f"{where}.cycle: expected an integer, got {_got(state, 'cycle')}"
    return _list_problem(state, "assign", int, f"{where}.") or _list_problem(
        state, "remaining", str, f"{where}."
    )


def graph_problem(graph: Any) -> str | None:
    """What keeps ``graph`` from being a :func:`graph_record` (``None``: nothing).

    Args:
        graph: A parsed ``graph.json``.

    Returns:
        The first problem, naming the entry (``edges[2].target: 'x' is not a node``).
    """
    if not isinstance(graph, dict):
        return f"expected an object, got {_kind(graph)}"
    problem = (
        _string_problem(graph, "task", "")
        or _list_problem(graph, "agents", str)
        or _list_problem(graph, "subtasks", str)
        or _list_problem(graph, "nodes")
        or _list_problem(graph, "edges")
    )
    if problem:
        return problem
    for i, node in enumerate(graph["nodes"]):
        problem = _node_problem(node, f"nodes[{i}]")
        if problem:
            return problem
    order = {node["id"]: i for i, node in enumerate(graph["nodes"])}
    if len(order) < len(graph["nodes"]):
        return "nodes: two nodes have the same id"
    for i, edge in enumerate(graph["edges"]):
        problem = _edge_problem(edge, f"edges[{i}]", order)
        if problem:
            return problem
    return None if graph.get("final") is None else state_problem(graph["final"])


def state_at_cycle(run_dir: Path, cycle: int) -> dict[str, Any]:
    """The assignment and remaining nodes after cycle ``cycle`` (from ``cycles.csv``).

    Args:
        run_dir: A run directory.
        cycle: Cycle index (negative counts from the end).

    Returns:
        ``{t, cycle, assign, remaining}``.

    Raises:
        GocError: No readable ``cycles.csv``, no such cycle (the message gives the valid
            range), or a malformed row.
    """
    path = run_dir / "cycles.csv"
    try:
        text = read_text(path, MAX_CYCLES_BYTES, "a run's cycles.csv")
        rows = list(csv.DictReader(io.StringIO(text, newline="")))
    except FileReadError as exc:
        raise GocError(f"{path}: cannot read the run's cycles ({exc.reason})") from None
    except csv.Error as exc:
        raise GocError(f"{path}: cannot read the run's cycles ({exc})") from None
    if not -len(rows) <= cycle < len(rows):
        valid = (
            f"valid: --cycle 0 to {len(rows) - 1} (-{len(rows)} to -1 count from the end)"
            if rows
            else "it has none to draw"
        )
        raise GocError(f"{path}: no cycle {cycle}; the run has {len(rows)} cycles; {valid}")
    try:
        row = rows[cycle]
        return {
            "t": float(row["t"]),
            "cycle": int(row["cycle"]),
            "assign": [int(a) for a in row["assignment"].split()],
            "remaining": row["remaining"].split(),
        }
    except (KeyError, ValueError, TypeError, AttributeError) as exc:
        raise GocError(
            f"{path}: row of cycle {cycle} is malformed ({type(exc).__name__}: {exc})"
        ) from None


def image_formats() -> list[str]:
    """The file name endings ``--out`` takes: what matplotlib's Agg canvas writes."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    return sorted(set(FigureCanvasAgg.get_supported_filetypes()) - NOT_WRITTEN)


def check_image_path(out: Path) -> None:
    """Raise unless ``out`` can be the figure's file (checked before any work).

    Raises:
        ConfigError: ``out`` is a directory, or its name does not end in ``.png`` or
            another format matplotlib writes (the message lists them).
    """
    if out.is_dir():
        example = out / "graph.png"
        raise ConfigError(f"--out {out}: is a directory; give a file name, e.g. {example}")
    ending = out.suffix.lower().lstrip(".")
    formats = image_formats()
    if ending not in formats:
        got = f"ends in {out.suffix!r}" if out.suffix else "has no file name ending"
        listed = ", ".join(f".{f}" for f in formats)
        raise ConfigError(
            f"--out {out}: {got}; give a .png file (or another format matplotlib writes: {listed})"
        )


def run_state(graph: dict[str, Any], run_dir: Path, cycle: int | None = None) -> dict[str, Any]:
    """The state to draw: after cycle ``cycle`` of the run, or its end when ``None``.

    A run without cycles is drawn at its start (every node remaining).
    """
    if cycle is not None:
        return state_at_cycle(run_dir, cycle)
    if graph.get("final") is not None:
        return graph["final"]
    return {"t": 0.0, "cycle": 0, "assign": [], "remaining": [n["id"] for n in graph["nodes"]]}


def node_agents(graph: dict[str, Any], node: dict[str, Any], assign: Sequence[int]) -> list[int]:
    """Agent indices acting at ``node`` under ``assign`` (``-1``: not known)."""
    agents = {name: i for i, name in enumerate(graph["agents"])}
    subtasks = {name: k for k, name in enumerate(graph["subtasks"])}
    out = []
    for actor in node["actors"]:
        if actor["kind"] == "agent":
            out.append(agents.get(actor["name"], -1))
        else:
            k = subtasks.get(actor["name"], -1)
            out.append(int(assign[k]) if 0 <= k < len(assign) else -1)
    return out


def layout(graph: dict[str, Any]) -> dict[str, tuple[float, float]]:
    """Node positions: x = longest path from a source, y = minus the subtask/agent row.

    Args:
        graph: A :func:`graph_record` (nodes in topological order).

    Returns:
        Node id -> ``(x, y)``; nodes that would overlap are spread vertically.
    """
    preds: dict[str, list[str]] = {n["id"]: [] for n in graph["nodes"]}
    for e in graph["edges"]:
        preds[e["target"]].append(e["source"])
    depth: dict[str, int] = {}
    for n in graph["nodes"]:
        depth[n["id"]] = 1 + max((depth[p] for p in preds[n["id"]]), default=-1)
    lanes = [("subtask", s) for s in graph["subtasks"]] + [("agent", a) for a in graph["agents"]]
    row = {lane: i for i, lane in enumerate(lanes)}
    pos: dict[str, tuple[float, float]] = {}
    taken: dict[tuple[int, float], int] = {}
    for n in graph["nodes"]:
        rows = [row.get((a["kind"], a["name"]), len(lanes)) for a in n["actors"]] or [len(lanes)]
        y = -sum(rows) / len(rows)
        key = (depth[n["id"]], y)
        shift = taken.get(key, 0)
        taken[key] = shift + 1
        pos[n["id"]] = (float(depth[n["id"]]), y - 0.35 * shift)
    return pos


def draw_graph(
    graph: dict[str, Any], state: dict[str, Any], out: Path, title: str | None = None
) -> Path:
    """Draw ``graph`` in ``state`` to the PNG file ``out``.

    Args:
        graph: A :func:`graph_record`.
        state: ``{t, cycle, assign, remaining}`` (``graph["final"]`` or
            :func:`state_at_cycle`).
        out: The PNG file to write.
        title: The figure title (default: task, time, cycle and nodes complete).

    Every text (node ids, names, the title) is drawn as the literal string, never as
    mathtext or LaTeX (:func:`plain_text`).

    Returns:
        ``out``, the file written.

    Raises:
        GocError: ``out`` cannot be written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pos = layout(graph)
    xs = [p[0] for p in pos.values()] or [0.0]
    ys = [p[1] for p in pos.values()] or [0.0]
    width = min(40.0, max(6.0, 1.4 * (max(xs) - min(xs) + 2)))
    height = min(30.0, max(3.5, 1.0 * (max(ys) - min(ys) + 2)))
    with plain_text():
        fig, ax = plt.subplots(figsize=(width, height))
        try:
            _draw(ax, graph, state, pos, title)
            _save(fig, out)
        finally:
            plt.close(fig)
    return out


@contextlib.contextmanager
def plain_text() -> Iterator[None]:
    r"""Matplotlib draws every text made and rendered inside as the literal string.

    Node ids, task, agent and run names come from the user's files: with matplotlib's
    defaults a ``$`` in one starts mathtext (``place_$\undefinedmacro{x}^$`` makes
    ``savefig`` raise) and ``text.usetex`` would hand it to LaTeX. Inside, the rc
    parameters ``text.parse_math`` and ``text.usetex`` are off; a text object reads them
    when it is made (tick labels: when the figure is drawn), so the figure must be made,
    drawn and saved inside.
    """
    import matplotlib

    with matplotlib.rc_context({"text.parse_math": False, "text.usetex": False}):
        yield


def _draw(
    ax: Any,
    graph: dict[str, Any],
    state: dict[str, Any],
    pos: dict[str, tuple[float, float]],
    title: str | None,
) -> None:
    remaining = set(state["remaining"])
    xs = [p[0] for p in pos.values()] or [0.0]
    ys = [p[1] for p in pos.values()] or [0.0]
    _draw_edges(ax, graph, pos)
    for node in graph["nodes"]:
        agents = node_agents(graph, node, state["assign"])
        _draw_node(ax, pos[node["id"]], agents, node["id"] not in remaining)
        x, y = pos[node["id"]]
        ax.text(x, y - RADIUS - 0.08, node["id"], ha="center", va="top", fontsize=7)
    _legend(ax, graph)
    done = len(graph["nodes"]) - len(remaining & {n["id"] for n in graph["nodes"]})
    ax.set_title(
        title
        or f"{graph['task']}: t = {state['t']:.2f} s (cycle {state['cycle']}), "
        f"{done}/{len(graph['nodes'])} nodes complete"
    )
    ax.set_xlim(min(xs) - 0.8, max(xs) + 0.8)
    ax.set_ylim(min(ys) - 0.9, max(ys) + 0.6)
    ax.set_aspect("equal")
    ax.axis("off")


def _save(fig: Any, out: Path) -> None:
    """``fig`` as the file ``out`` (its format from the name).

    Raises:
        GocError: It cannot be written (its directory cannot be made, no permission, a
            format matplotlib does not know).
    """
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=100, bbox_inches="tight")
    except (OSError, ValueError, RuntimeError) as exc:
        raise GocError(f"{out}: cannot write the figure ({exc})") from None


def agent_color(i: int) -> tuple[float, float, float, float]:
    """The colour of agent ``i`` (grey when unknown)."""
    import matplotlib

    if i < 0:
        return (0.6, 0.6, 0.6, 1.0)
    return matplotlib.colormaps["tab10"](i % 10)


def _draw_edges(ax: Any, graph: dict[str, Any], pos: dict[str, tuple[float, float]]) -> None:
    for e in graph["edges"]:
        ax.annotate(
            "",
            xy=pos[e["target"]],
            xytext=pos[e["source"]],
            arrowprops={
                "arrowstyle": "-|>",
                "color": "0.15" if e["hold"] else "0.55",
                "linestyle": "-" if e["hold"] else "--",
                "shrinkA": 16,
                "shrinkB": 16,
                "connectionstyle": "arc3,rad=0.12",
                "linewidth": 1.2,
            },
            zorder=1,
        )


def _draw_node(ax: Any, xy: tuple[float, float], agents: list[int], complete: bool) -> None:
    from matplotlib.patches import Circle, Wedge

    agents = agents or [-1]
    step = 360.0 / len(agents)
    for i, a in enumerate(agents):
        ax.add_patch(
            Wedge(
                xy,
                RADIUS,
                90 + i * step,
                90 + (i + 1) * step,
                facecolor=agent_color(a),
                alpha=1.0 if complete else 0.3,
                linewidth=0,
                zorder=2,
            )
        )
    ax.add_patch(
        Circle(
            xy,
            RADIUS,
            fill=False,
            edgecolor="black" if complete else "0.35",
            linestyle="-" if complete else "--",
            linewidth=2.0 if complete else 1.2,
            zorder=3,
        )
    )


def _legend(ax: Any, graph: dict[str, Any]) -> None:
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], marker="o", linestyle="", markersize=10, color=agent_color(i), label=name)
        for i, name in enumerate(graph["agents"])
    ]
    handles += [
        Line2D(
            [],
            [],
            marker="o",
            linestyle="",
            markersize=10,
            markerfacecolor="0.4",
            markeredgecolor="black",
            markeredgewidth=2,
            label="complete",
        ),
        Line2D(
            [],
            [],
            marker="o",
            linestyle="",
            markersize=10,
            markerfacecolor="0.85",
            markeredgecolor="0.35",
            label="remaining",
        ),
    ]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)

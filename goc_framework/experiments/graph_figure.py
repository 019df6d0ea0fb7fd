"""A run's graph of constraints as a picture (like the paper's Fig. 2).

:func:`graph_record` is what ``goc run`` saves as ``graph.json`` in the run directory: the
graph's nodes (with who acts at each), its edges, and the final assignment and remaining
nodes. :func:`draw_graph` draws one state of it: columns are the depth of a node in the
DAG, rows its subtask (or static agent); each node is filled with the colour of the agent
that the assignment gives it (split into wedges where several agents meet), solid with a
black rim when complete, pale with a dashed rim while it remains. Hold edges (an object
carried along them) are solid arrows, other edges dashed.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from goc_framework.errors import GocError
from goc_framework.interfaces.planner import CycleRecord
from goc_framework.model.graph import TaskGraph

RADIUS = 0.3
"""Node radius in layout units (one unit between columns and between rows)."""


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
    """``run_dir/graph.json``.

    Raises:
        GocError: The run directory has no readable ``graph.json``.
    """
    path = run_dir / "graph.json"
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise GocError(f"{path}: cannot read the run's graph ({exc})") from None


def state_at_cycle(run_dir: Path, cycle: int) -> dict[str, Any]:
    """The assignment and remaining nodes after cycle ``cycle`` (from ``cycles.csv``).

    Args:
        run_dir: A run directory.
        cycle: Cycle index (negative counts from the end).

    Returns:
        ``{t, cycle, assign, remaining}``.

    Raises:
        GocError: No ``cycles.csv``, or no such cycle.
    """
    path = run_dir / "cycles.csv"
    try:
        with path.open(newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise GocError(f"{path}: cannot read the run's cycles ({exc})") from None
    if not -len(rows) <= cycle < len(rows):
        raise GocError(f"{path}: no cycle {cycle}; the run has {len(rows)} cycles")
    row = rows[cycle]
    return {
        "t": float(row["t"]),
        "cycle": int(row["cycle"]),
        "assign": [int(a) for a in row["assignment"].split()],
        "remaining": row["remaining"].split(),
    }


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

    Returns:
        ``out``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pos = layout(graph)
    remaining = set(state["remaining"])
    xs = [p[0] for p in pos.values()] or [0.0]
    ys = [p[1] for p in pos.values()] or [0.0]
    width = min(40.0, max(6.0, 1.4 * (max(xs) - min(xs) + 2)))
    height = min(30.0, max(3.5, 1.0 * (max(ys) - min(ys) + 2)))
    fig, ax = plt.subplots(figsize=(width, height))
    try:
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
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=100, bbox_inches="tight")
    finally:
        plt.close(fig)
    return out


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

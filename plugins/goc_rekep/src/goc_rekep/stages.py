"""Linearising a graph of constraints into ReKep's single sequence of stages.

ReKep plans a totally ordered sequence with a static assignment (paper Sec. III-A). The
assignment is decided once, from the first observation: the one that minimises the total
distance from the agents' start positions to the keypoints their subtasks grasp, among the
assignments under which every agent can hold one object at a time. The stages are then a
topological order of the nodes, with the extra edges (release -> next grasp) that sequence
every agent's grasp-to-release intervals; stage ``i`` is node ``i``.

A GoC edge constraint ``phi_ab`` must hold on ``[t_a, t_b]``; in the sequence this interval
covers the stages after ``a`` up to and including ``b``. Those edges are the *path
constraints* of each stage they span.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from goc_framework.errors import GocError
from goc_framework.model.constraints import Grasp
from goc_framework.model.graph import Edge, TaskGraph, topological_order
from goc_framework.planning.traversal import sequence_holds

ENUMERATE_BELOW = 4096
"""Every assignment is scored while there are at most this many (``M ** K``); else greedy."""


@dataclass(frozen=True)
class Stage:
    """One stage of the sequence: one node of the graph.

    Attributes:
        index: Position in the sequence.
        node: The node id.
        agents: The acting agents under the static assignment.
        path_edges: The edges whose interval spans this stage (source earlier, target here
            or later); their constraints must hold while the stage runs.
    """

    index: int
    node: str
    agents: tuple[int, ...]
    path_edges: tuple[Edge, ...]


def node_actors(task: TaskGraph, assign: Sequence[int]) -> dict[str, tuple[int, ...]]:
    """Node id -> acting agents under ``assign``."""
    return {v: task.actors_of(n, assign) for v, n in task.nodes.items()}


def holds_feasible(task: TaskGraph, assign: Sequence[int]) -> list[tuple[str, str]] | None:
    """The extra edges that sequence each agent's hold intervals, or ``None`` if none exist."""
    edges = [(e.source, e.target) for e in task.edges]
    return sequence_holds(task, list(task.nodes), edges, node_actors(task, assign))


def subtask_anchors(task: TaskGraph) -> dict[int, str]:
    """Subtask row -> the keypoint its first grasp (in topological order) reaches for.

    A subtask without a grasp is anchored at the first keypoint its nodes read, if any.
    """
    anchors: dict[int, str] = {}
    fallback: dict[int, str] = {}
    for v in task.order:
        node = task.nodes[v]
        for k in task.subtasks_of(node):
            for c in node.constraints:
                if isinstance(c, Grasp) and k not in anchors:
                    anchors[k] = c.keypoint_name
                if c.keypoints() and k not in fallback:
                    fallback[k] = c.keypoints()[0]
    return {**fallback, **anchors}


def assignment_cost(
    assign: Sequence[int],
    q0: np.ndarray,
    anchors: Mapping[int, str],
    keypoints: Mapping[str, np.ndarray],
) -> float:
    """``sum_k |q0_{A(k)} - p_{anchor(k)}|`` [m]: start-to-grasp distance of every subtask."""
    return float(
        sum(
            np.linalg.norm(q0[assign[k], :3] - np.asarray(keypoints[kp], float))
            for k, kp in anchors.items()
        )
    )


def static_assignment(
    task: TaskGraph, q0: np.ndarray, keypoints: Mapping[str, np.ndarray]
) -> tuple[int, ...]:
    """The assignment decided once at reset (see the module docstring).

    Every assignment is scored while there are at most :data:`ENUMERATE_BELOW`; beyond,
    each subtask goes to its nearest agent (round robin if that is infeasible).

    Args:
        task: The task graph.
        q0: ``(M, 4)`` start configurations.
        keypoints: Keypoint positions of the first observation [m].

    Returns:
        The agent index of every subtask.

    Raises:
        GocError: No assignment tried lets every agent hold one object at a time.
    """
    m, k = task.num_agents, len(task.subtasks)
    anchors = subtask_anchors(task)
    if m**k <= ENUMERATE_BELOW:
        tries = sorted(
            itertools.product(range(m), repeat=k),
            key=lambda a: assignment_cost(a, q0, anchors, keypoints),
        )
    else:
        nearest = [
            int(
                np.argmin(
                    np.linalg.norm(q0[:, :3] - np.asarray(keypoints[anchors[i]], float), axis=1)
                )
            )
            if i in anchors
            else i % m
            for i in range(k)
        ]
        tries = [tuple(nearest), tuple(i % m for i in range(k))]
    for assign in tries:
        if holds_feasible(task, assign) is not None:
            return tuple(int(j) for j in assign)
    raise GocError(
        f"task {task.name!r}: no static assignment lets every agent hold one object at a time"
    )


def linearise(task: TaskGraph, assign: Sequence[int]) -> list[Stage]:
    """The sequence of stages of ``task`` under the static assignment ``assign``.

    Raises:
        GocError: ``assign`` does not let every agent hold one object at a time.
    """
    extra = holds_feasible(task, assign)
    if extra is None:
        raise GocError(f"assignment {list(assign)} makes an agent hold two objects at once")
    edges = [(e.source, e.target) for e in task.edges]
    order = topological_order(list(task.nodes), [*edges, *extra])
    rank = {v: i for i, v in enumerate(order)}
    actors = node_actors(task, assign)
    return [
        Stage(
            index=i,
            node=v,
            agents=actors[v],
            path_edges=tuple(e for e in task.edges if rank[e.source] < i <= rank[e.target]),
        )
        for i, v in enumerate(order)
    ]

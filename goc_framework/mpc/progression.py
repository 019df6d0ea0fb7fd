r"""Phase backtracking and progression (paper Algorithm 1, lines 1-6 and 13-20).

A completed node's outgoing *cut edge* (an edge from ``V \\ R`` into ``R``) whose
constraint is violated by at least ``epsilon_b`` sends its source back into ``R``; a next
node whose crossing is at most the cutoff ``tau`` away and whose constraints hold to
``epsilon`` leaves ``R``. Both read the observed operands, with a held keypoint's grasp
offset ``r_k = p_k - q_holder`` recorded when its grasp completed.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from goc_framework.interfaces.events import Backtrack
from goc_framework.interfaces.world import Observation
from goc_framework.model.constraints import Constraint, Release
from goc_framework.model.graph import Edge, TaskGraph
from goc_framework.planning.observed import operand_vector

SETTLE_JUMP = 0.02
"""Largest change of an observed grasp offset from one cycle to the next that settling
follows [m]."""

Settling = dict[str, tuple[int, float, np.ndarray, bool]]
"""Keypoint -> ``(holder, until [s], last offset [m], gripper seen closed)`` while its grasp
offset settles."""


def is_stale(c: Constraint, obs: Observation, max_age: float) -> bool:
    """Whether ``c`` reads a keypoint whose estimate is older than ``max_age`` [s]."""
    if max_age == float("inf"):
        return False  # the default: no keypoint is ever too old (skip the operand walk)
    return any(
        op.kind == "keypoint" and obs.keypoint_age.get(op.ref, 0.0) > max_age for op in c.operands
    )


def violation(
    c: Constraint, actors: tuple[int, ...], obs: Observation, offsets: Mapping[str, np.ndarray]
) -> float:
    """``max(phi(z))`` of ``c`` on the observed operands ``z`` (<= 0: satisfied)."""
    return c.violation(operand_vector(c, actors, obs, offsets))


def first_violated_cut_edge(
    task: TaskGraph,
    remaining: set[str],
    assign: tuple[int, ...],
    obs: Observation,
    offsets: Mapping[str, np.ndarray],
    epsilon: float,
    max_age: float,
) -> Backtrack | None:
    """Lines 1-2: the first cut edge with a constraint violated by at least ``epsilon``.

    Edges are taken in :meth:`~goc_framework.model.graph.TaskGraph.cut_edges` order and
    their constraints in order; a constraint that reads a stale keypoint is skipped.

    Returns:
        The backtrack it causes (its source returns to ``R``), or ``None``.
    """
    for e in task.cut_edges(remaining):
        actors = task.actors_of(task.nodes[e.source], assign)
        for c in e.constraints:
            if is_stale(c, obs, max_age):
                continue
            viol = violation(c, actors, obs, offsets)
            if viol >= epsilon:
                return Backtrack(
                    node=e.source,
                    edge=f"{e.source}->{e.target}",
                    agents=list(actors),
                    violation=viol,
                    t=obs.t,
                )
    return None


def node_holds(
    task: TaskGraph,
    node_id: str,
    assign: tuple[int, ...],
    obs: Observation,
    offsets: Mapping[str, np.ndarray],
    epsilon: float,
    max_age: float,
) -> bool:
    """Line 16: whether every constraint of the node holds to ``epsilon`` on fresh operands."""
    node = task.nodes[node_id]
    actors = task.actors_of(node, assign)
    return all(
        not is_stale(c, obs, max_age) and violation(c, actors, obs, offsets) <= epsilon
        for c in node.constraints
    )


def record_grasp(
    task: TaskGraph,
    node_id: str,
    assign: tuple[int, ...],
    obs: Observation,
    offsets: dict[str, np.ndarray],
    settling: Settling,
    settle_time: float,
) -> None:
    """Write ``r_k = p_k - q_holder`` into ``offsets`` for the keypoints a completed grasp carries.

    Each starts settling (:func:`settle_offsets`) for ``settle_time`` [s].
    """
    for e in task.edges:
        if e.source == node_id and e.held_keypoints:
            holder = task.holder(e, assign)
            for k in e.held_keypoints:
                offsets[k] = np.asarray(obs.keypoints[k], float) - obs.q[holder][:3]
                settling[k] = (holder, obs.t + settle_time, offsets[k], _closed(obs, holder))


def settle_offsets(obs: Observation, offsets: dict[str, np.ndarray], settling: Settling) -> None:
    """Let each settling ``r_k`` in ``offsets`` follow the observed object in its gripper.

    A closing gripper centres the object between its fingers and a held object may slip,
    so the offset recorded at the grasp drifts from the true one; during the settling
    time the offset is the observed one as long as it changes by at most
    :data:`SETTLE_JUMP` from one cycle to the next. A larger jump (the object knocked
    out) ends the settling, and backtracking takes over. So does the holder's gripper
    observed open after it was observed closed (the object released): the offset would
    otherwise follow the gripper rising away from it (with an unbounded settling time,
    ``planner.grasp_settle=inf``).
    """
    for k, (holder, until, last, seen) in list(settling.items()):
        closed = _closed(obs, holder)
        released = seen and not closed
        if obs.t > until or k not in offsets or k not in obs.keypoints or released:
            del settling[k]
            continue
        new = np.asarray(obs.keypoints[k], float) - np.asarray(obs.q[holder][:3], float)
        if float(np.linalg.norm(new - last)) > SETTLE_JUMP:
            del settling[k]
            continue
        offsets[k] = new
        settling[k] = (holder, until, new, seen or closed)


def end_holds(task: TaskGraph, remaining: set[str]) -> list[Edge]:
    """Hold edges into completed final nodes that do not release what they carry.

    A graph that ends with an object held (a ``hold`` edge into a node with no outgoing
    edges and no ``release`` of the held keypoint) keeps it held once that node is
    complete: its holder's gripper stays closed after the graph is done.
    """
    done = {v for v in task.nodes if v not in remaining}
    final = done - {e.source for e in task.edges}
    return [
        e
        for e in task.edges
        if e.source in done
        and e.target in final
        and e.held_keypoints
        and not set(e.held_keypoints) & _released(task, e.target)
    ]


def _released(task: TaskGraph, node_id: str) -> set[str]:
    """The keypoints that node ``node_id``'s ``release`` constraints let go of."""
    return {c.keypoint_name for c in task.nodes[node_id].constraints if isinstance(c, Release)}


def holding_edges(task: TaskGraph, remaining: set[str]) -> list[Edge]:
    """The hold edges whose keypoints are held now: cut edges and :func:`end_holds`."""
    return [e for e in task.cut_edges(remaining) if e.held_keypoints] + end_holds(task, remaining)


def _closed(obs: Observation, holder: int) -> bool:
    """Whether agent ``holder``'s gripper is observed closed."""
    closed = np.asarray(obs.gripper_closed, bool).reshape(-1)
    return holder < closed.size and bool(closed[holder])


def holders(task: TaskGraph, remaining: set[str], assign: tuple[int, ...]) -> dict[str, int]:
    """Keypoint -> the agent holding it: the hold edges out of completed nodes.

    Those into remaining nodes, and those into completed final nodes that keep it
    (:func:`end_holds`).
    """
    return {
        k: task.holder(e, assign) for e in holding_edges(task, remaining) for k in e.held_keypoints
    }


def grippers_closed(task: TaskGraph, remaining: set[str], assign: tuple[int, ...]) -> np.ndarray:
    """``(M,)`` closed exactly for the agents that hold something.

    Inside a grasp-to-release interval, and after a final node that keeps its object held
    (:func:`end_holds`), for good once the graph is done.
    """
    closed = np.zeros(task.num_agents, dtype=bool)
    for e in holding_edges(task, remaining):
        closed[task.holder(e, assign)] = True
    return closed

"""Nodes returning to and leaving ``R``: backtracking and progression of Algorithm 1.

Backtracking is lines 1-6, progression lines 13-20.

Both are pure: they read the cycle's state and return what changes
(:class:`Backtracked`, :class:`Progressed`), which the cycle applies
(:class:`~goc_framework.mpc.episode_state.EpisodeState`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from goc_framework.interfaces.events import Backtrack, Progress
from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import TaskGraph
from goc_framework.mpc import progression
from goc_framework.mpc.options import CycleOptions
from goc_framework.planning.agent_rows import AgentRow, passed_at_rest
from goc_framework.planning.assignment.candidates import Candidate
from goc_framework.planning.slots import TimingSolution


class StateView(Protocol):
    """The pieces of the episode's state progression reads (an ``EpisodeState`` has them)."""

    remaining: set[str]
    assign: tuple[int, ...]
    offsets: dict[str, np.ndarray]
    settling: progression.Settling


@dataclass(frozen=True)
class Graph:
    """What progression reads of the task graph, computed once per controller.

    Attributes:
        task: The task graph.
        preds: Node -> its predecessors.
        gripper_nodes: The nodes that act with a gripper.
    """

    task: TaskGraph
    preds: Mapping[str, tuple[str, ...]]
    gripper_nodes: frozenset[str]

    @classmethod
    def of(cls, task: TaskGraph) -> Graph:
        """The predecessors and gripper nodes of ``task``."""
        preds: dict[str, list[str]] = {v: [] for v in task.nodes}
        for e in task.edges:
            preds[e.target].append(e.source)
        gripper = frozenset(v for v, n in task.nodes.items() if n.gripper is not None)
        return cls(task, {v: tuple(p) for v, p in preds.items()}, gripper)


@dataclass(frozen=True)
class Backtracked:
    """Lines 1-6: the sources of violated cut edges, back in ``R``.

    Attributes:
        nodes: The nodes that return to ``R``, in order.
        agents: The agents acting at them (they turn towards their new next point).
        events: One :class:`~goc_framework.interfaces.events.Backtrack` per node.
    """

    nodes: tuple[str, ...]
    agents: frozenset[int]
    events: tuple[Backtrack, ...]


@dataclass(frozen=True)
class Progressed:
    """Lines 13-20: the nodes that progressed and what they leave behind.

    Attributes:
        nodes: The progressed nodes, in order (they leave ``R``).
        stopped: The agents that progressed a node passed at rest: they stop where they are
            (their splines were about to stop them at its waypoint, which they need no
            longer reach) and turn towards their next point.
        last_gripper: Agent -> where it acted at a gripper node that progressed [m, rad].
        offsets: The grasp offsets with those the progressed grasps recorded [m].
        settling: The settling offsets with those the progressed grasps started.
        events: One :class:`~goc_framework.interfaces.events.Progress` per node.
    """

    nodes: tuple[str, ...]
    stopped: set[int]
    last_gripper: dict[int, np.ndarray]
    offsets: dict[str, np.ndarray]
    settling: progression.Settling
    events: tuple[Progress, ...]


def backtrack(
    task: TaskGraph,
    remaining: set[str],
    assign: tuple[int, ...],
    obs: Observation,
    offsets: Mapping[str, np.ndarray],
    opts: CycleOptions,
) -> Backtracked:
    """Lines 1-6: while a cut-edge constraint is violated, its source returns to ``R``.

    Each violation is :func:`progression.first_violated_cut_edge` on ``R`` with the sources
    found before it, by at least ``backtrack_epsilon`` on keypoints at most
    ``max_keypoint_age`` old.
    """
    r = set(remaining)
    events: list[Backtrack] = []
    while (
        ev := progression.first_violated_cut_edge(
            task, r, assign, obs, offsets, opts.backtrack_epsilon, opts.max_keypoint_age
        )
    ) is not None:
        r.add(ev.node)
        events.append(ev)
    agents = frozenset(j for ev in events for j in ev.agents)
    return Backtracked(tuple(ev.node for ev in events), agents, tuple(events))


def progress(
    graph: Graph,
    state: StateView,
    obs: Observation,
    cand: Candidate,
    rows: Sequence[AgentRow],
    timing: TimingSolution,
    opts: CycleOptions,
) -> Progressed:
    """Lines 13-20: progress each next node whose crossing is within the cutoff and holds.

    Every agent acting at the node must have it next and reach it within ``cutoff`` [s],
    the node must have no remaining predecessor, and its constraints must hold
    (:func:`progression.node_holds`, to ``epsilon`` on keypoints at most
    ``max_keypoint_age`` old). Nodes are taken in agent order (reproducible); each sees
    ``R`` and the grasp offsets as the nodes before it left them.
    """
    task = graph.task
    remaining, offsets, settling = set(state.remaining), dict(state.offsets), dict(state.settling)
    nodes: list[str] = []
    stopped: set[int] = set()
    grips: dict[int, np.ndarray] = {}
    events: list[Progress] = []
    for v in dict.fromkeys(p[0] for p in cand.paths.paths if p):
        acting = cand.actors[v]
        if any(rows[j].keys[0] != v or timing.taus[j][0] > opts.cutoff for j in acting):
            continue
        if any(u in remaining for u in graph.preds[v]) or not progression.node_holds(
            task, v, state.assign, obs, offsets, opts.epsilon, opts.max_keypoint_age
        ):
            continue
        remaining.discard(v)
        nodes.append(v)
        if passed_at_rest(v, cand.actors, graph.gripper_nodes):
            stopped.update(acting)
        if v in graph.gripper_nodes:
            grips.update({j: np.asarray(obs.q[j], float).copy() for j in acting})
        progression.record_grasp(task, v, state.assign, obs, offsets, settling, opts.grasp_settle)
        events.append(Progress(node=v, agents=list(acting), t=obs.t))
    return Progressed(tuple(nodes), stopped, grips, offsets, settling, tuple(events))

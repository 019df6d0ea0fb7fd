"""Graphs of constraints: agents, keypoints, subtasks, nodes, edges (paper Sec. III-B).

A GoC ``G = (V, E, Phi_V, Phi_E)`` is a DAG whose nodes carry waypoint constraints and
whose edges carry edge constraints. Each node names who acts at it: the agent that the
assignment gives a subtask, or a static agent; a node with several actors synchronises
them. An assignment is stored as a vector ``assign`` of length ``K`` with ``assign[k]`` the
agent index of subtask ``k``: the row-stochastic matrix ``A`` of the paper is
:func:`assignment_matrix`.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Literal

import numpy as np

from goc_framework.errors import GocError
from goc_framework.model.constraints import Constraint, Hold
from goc_framework.model.workspace import Workspace


@dataclass(frozen=True)
class Agent:
    """One agent (robot arm or free gripper).

    Attributes:
        name: Agent name; its position in :attr:`TaskGraph.agents` is its index.
        base: Base position [m], or ``None`` when the world supplies its own robots.
        reach: Reach radius around ``base`` [m], or ``None``.
        workspace: Where the world says the agent's gripper can get to
            (:class:`~goc_framework.model.workspace.Workspace`), or ``None`` (unknown; the
            episode attaches the world's after its reset, see :func:`with_workspaces`).
    """

    name: str
    base: np.ndarray | None = None
    reach: float | None = None
    workspace: Workspace | None = None


@dataclass(frozen=True)
class KeypointSpec:
    """A named 3-D point: an object's centroid, a corner of a cloth, or a fixed world point.

    Attributes:
        name: Keypoint name.
        object: Object (actor) whose centroid this keypoint tracks, or ``None``.
        position: Fixed world position [m] when ``object`` is ``None``.
        corner: ``(sx, sy)`` with entries in ``{-1, 1}``: the keypoint is the corner of the
            cloth ``object`` in the world direction ``(sx, sy)`` from its centre (as laid
            out at reset), or ``None``.
        offset: ``r_o`` [m] in the frame of ``object``: the keypoint is the point
            ``c + R r_o`` of the body with centre ``c`` and orientation ``R`` (a cup's
            handle), or ``None`` for the centre itself.
    """

    name: str
    object: str | None = None
    position: np.ndarray | None = None
    corner: tuple[int, int] | None = None
    offset: np.ndarray | None = None


@dataclass(frozen=True)
class ActorRef:
    """Who acts at a node: the agent assigned to a subtask, or a static agent."""

    kind: Literal["subtask", "agent"]
    name: str


@dataclass
class Node:
    """A node ``v`` with its waypoint constraints ``phi_v``."""

    id: str
    actors: tuple[ActorRef, ...]
    constraints: tuple[Constraint, ...] = ()

    @property
    def gripper(self) -> str | None:
        """``"close"``/``"open"`` when a constraint of this node commands the gripper."""
        for c in self.constraints:
            if c.gripper is not None:
                return c.gripper
        return None


@dataclass
class Edge:
    """An edge ``(a, b)`` with its edge constraints ``phi_ab``."""

    source: str
    target: str
    constraints: tuple[Constraint, ...] = ()

    @property
    def held_keypoints(self) -> tuple[str, ...]:
        """Keypoints carried along this edge (its ``hold`` constraints)."""
        return tuple(c.keypoint_name for c in self.constraints if isinstance(c, Hold))


@dataclass
class TaskGraph:
    """A validated graph of constraints with its agents, keypoints and subtasks.

    Build one with :func:`goc_framework.model.task_file.load_task`; the constructor assumes
    valid input (names resolve, the graph is acyclic).
    """

    name: str
    agents: tuple[Agent, ...]
    keypoints: dict[str, KeypointSpec]
    subtasks: tuple[str, ...]
    nodes: dict[str, Node]
    edges: tuple[Edge, ...]
    scene: dict[str, Any] = field(default_factory=dict)
    goal: tuple[Constraint, ...] = ()
    source: str = "<dict>"

    @property
    def num_agents(self) -> int:
        """``M``."""
        return len(self.agents)

    @cached_property
    def agent_index(self) -> dict[str, int]:
        """Agent name -> index."""
        return {a.name: i for i, a in enumerate(self.agents)}

    @cached_property
    def subtask_index(self) -> dict[str, int]:
        """Subtask name -> row of ``A``."""
        return {s: k for k, s in enumerate(self.subtasks)}

    @cached_property
    def order(self) -> tuple[str, ...]:
        """Node ids in breadth-first topological order (see :func:`topological_order`)."""
        return topological_order(list(self.nodes), [(e.source, e.target) for e in self.edges])

    @cached_property
    def rank(self) -> dict[str, int]:
        """Node id -> position in :attr:`order`."""
        return {v: i for i, v in enumerate(self.order)}

    @cached_property
    def ancestors(self) -> dict[str, frozenset[str]]:
        """Node id -> every node with a path to it (excluding itself)."""
        preds: dict[str, list[str]] = {v: [] for v in self.nodes}
        for e in self.edges:
            preds[e.target].append(e.source)
        out: dict[str, frozenset[str]] = {}
        for v in self.order:
            acc: set[str] = set()
            for u in preds[v]:
                acc.add(u)
                acc |= out[u]
            out[v] = frozenset(acc)
        return out

    def actors_of(self, node: Node, assign: Sequence[int]) -> tuple[int, ...]:
        """Agent indices acting at ``node`` under the assignment ``assign``."""
        return tuple(
            assign[self.subtask_index[r.name]] if r.kind == "subtask" else self.agent_index[r.name]
            for r in node.actors
        )

    def subtasks_of(self, node: Node) -> tuple[int, ...]:
        """Rows of ``A`` (subtask indices) that decide who acts at ``node``."""
        return tuple(self.subtask_index[r.name] for r in node.actors if r.kind == "subtask")

    def hold_actor(self, edge: Edge) -> int:
        """Position, among the *target* node's actors, of whoever carries along ``edge``.

        The carrier is the actor of the source that the edge's ``hold`` names (its
        ``actor_index``), which the task file checks also acts at the target.
        """
        hold = next(c for c in edge.constraints if isinstance(c, Hold))
        ref = self.nodes[edge.source].actors[hold.actor_index]
        return self.nodes[edge.target].actors.index(ref)

    def holder(self, edge: Edge, assign: Sequence[int]) -> int:
        """The agent that carries the keypoints of a ``hold`` edge under ``assign``."""
        return self.actors_of(self.nodes[edge.target], assign)[self.hold_actor(edge)]

    def cut_edges(self, remaining: Iterable[str]) -> list[Edge]:
        """``E ∩ ((V - R) x R)``: edges from a completed node into a remaining one."""
        rem = set(remaining)
        return [e for e in self.edges if e.source not in rem and e.target in rem]

    def edges_within(self, remaining: Iterable[str]) -> list[Edge]:
        """Edges of the subgraph induced by ``R``."""
        rem = set(remaining)
        return [e for e in self.edges if e.source in rem and e.target in rem]


def topological_order(nodes: Sequence[str], edges: Iterable[tuple[str, str]]) -> tuple[str, ...]:
    """Breadth-first topological order (Kahn's algorithm with a FIFO queue).

    Sources come first in the order of ``nodes``; a node joins the queue when its last
    predecessor leaves it, so the result visits the DAG layer by layer.

    Args:
        nodes: Node ids; their order breaks ties.
        edges: ``(source, target)`` pairs.

    Returns:
        The nodes in topological order.

    Raises:
        GraphCycleError: The graph has a cycle (the error names its nodes).
    """
    position = {v: i for i, v in enumerate(nodes)}
    succ: dict[str, list[str]] = {v: [] for v in nodes}
    indeg = dict.fromkeys(nodes, 0)
    for a, b in edges:
        succ[a].append(b)
        indeg[b] += 1
    ready = deque(sorted((v for v in nodes if indeg[v] == 0), key=position.__getitem__))
    out: list[str] = []
    while ready:
        v = ready.popleft()
        out.append(v)
        for w in sorted(succ[v], key=position.__getitem__):
            indeg[w] -= 1
            if indeg[w] == 0:
                ready.append(w)
    if len(out) < len(nodes):
        raise GraphCycleError(find_cycle(nodes, succ))
    return tuple(out)


def find_cycle(nodes: Sequence[str], succ: Mapping[str, Sequence[str]]) -> list[str]:
    """One directed cycle of the graph, as a node list ending where it starts.

    A depth-first search from each unvisited node in the order of ``nodes``, successors in
    their listed order; it keeps its own stack (no recursion), so a cycle through thousands
    of nodes is found as quickly as a short one.
    """
    color = dict.fromkeys(nodes, 0)  # 0 unvisited, 1 on the current path, 2 finished
    for root in nodes:
        if color[root]:
            continue
        path = [root]
        todo = [iter(succ[root])]
        color[root] = 1
        while todo:
            w = next(todo[-1], None)
            if w is None:
                color[path.pop()] = 2
                todo.pop()
            elif color[w] == 1:
                return [*path[path.index(w) :], w]
            elif color[w] == 0:
                color[w] = 1
                path.append(w)
                todo.append(iter(succ[w]))
    return []


CYCLE_SHOWN = 20
"""Longest cycle a :class:`GraphCycleError` message lists in full (the longer ones are cut)."""


class GraphCycleError(GocError):
    """The graph is not acyclic."""

    def __init__(self, cycle: list[str]) -> None:
        self.cycle = cycle
        shown = cycle
        if len(cycle) > CYCLE_SHOWN:
            shown = [*cycle[: CYCLE_SHOWN - 4], f"... ({len(cycle) - 1} nodes in all)", *cycle[-3:]]
        super().__init__("cycle: " + " -> ".join(shown))


@dataclass(frozen=True)
class UnheldHold:
    """A ``hold`` whose keypoint is not in its carrier's hand at the edge's source.

    Attributes:
        edge: Index of the edge in the edge list.
        constraint: Index of the ``hold`` among the edge's constraints.
        keypoint: The held keypoint.
        carrier: The source's actor that carries along the edge.
        in_hand: The keypoints the carrier has in hand at the source.
    """

    edge: int
    constraint: int
    keypoint: str
    carrier: ActorRef
    in_hand: tuple[str, ...]


def first_unheld_hold(
    nodes: Mapping[str, Node],
    edges: Sequence[Edge],
    keypoints: Mapping[str, KeypointSpec],
    order: Sequence[str],
) -> UnheldHold | None:
    """The first ``hold`` that carries a keypoint its carrier does not have in hand.

    An actor has a keypoint in hand at node ``v`` when a constraint of ``v`` that closes
    its gripper (``grasp``) names it, or when a ``hold`` edge into ``v`` that it carries
    (:meth:`TaskGraph.hold_actor`) holds it: a hold chain. A keypoint of a rigid body (an
    object's centre or a point fixed in its frame, such as a handle) is in hand with any
    other keypoint of the same body; a cloth corner only by itself. A fixed world point
    (``position:``) is not checked. Holds must already be bound to their carrier
    (``actor_index``) and the graph acyclic.

    Args:
        nodes: The nodes by id.
        edges: The edges, in file order.
        keypoints: The keypoints by name.
        order: The nodes in topological order.

    Returns:
        The first offending ``hold`` (sources in ``order``, then edges in file order), or
        ``None``.
    """
    into: dict[str, list[Edge]] = {v: [] for v in nodes}
    out: dict[str, list[int]] = {v: [] for v in nodes}
    for i, e in enumerate(edges):
        into[e.target].append(e)
        out[e.source].append(i)
    for v in order:
        hands = _hands(nodes, nodes[v], into[v], keypoints)
        for i in out[v]:
            found = _unheld_on(edges[i], i, nodes[v], hands, keypoints)
            if found is not None:
                return found
    return None


def _body(keypoints: Mapping[str, KeypointSpec], name: str) -> tuple[str, str]:
    """What a keypoint moves with: its rigid body, or (a cloth corner, a point) itself."""
    spec = keypoints.get(name)
    if spec is not None and spec.object is not None and spec.corner is None:
        return "body", spec.object
    return "keypoint", name


def _hands(
    nodes: Mapping[str, Node],
    node: Node,
    into: Sequence[Edge],
    keypoints: Mapping[str, KeypointSpec],
) -> dict[ActorRef, dict[tuple[str, str], str]]:
    """Actor -> (body -> keypoint name) of what each actor of ``node`` has in hand there."""
    hands: dict[ActorRef, dict[tuple[str, str], str]] = {}

    def take(ref: ActorRef, name: str) -> None:
        hands.setdefault(ref, {}).setdefault(_body(keypoints, name), name)

    for c in node.constraints:
        if c.gripper == "close":
            ref = node.actors[int(getattr(c, "actor_index", 0))]
            for name in c.keypoints():
                take(ref, name)
    for e in into:
        for c in e.constraints:
            if isinstance(c, Hold):
                take(nodes[e.source].actors[c.actor_index], c.keypoint_name)
    return hands


def _unheld_on(
    edge: Edge,
    index: int,
    source: Node,
    hands: Mapping[ActorRef, Mapping[tuple[str, str], str]],
    keypoints: Mapping[str, KeypointSpec],
) -> UnheldHold | None:
    """The first ``hold`` of ``edge`` whose keypoint its carrier lacks at ``source``."""
    for k, c in enumerate(edge.constraints):
        if not isinstance(c, Hold):
            continue
        spec = keypoints.get(c.keypoint_name)
        if spec is None or spec.object is None:
            continue
        carrier = source.actors[c.actor_index]
        hand = hands.get(carrier, {})
        if _body(keypoints, c.keypoint_name) not in hand:
            return UnheldHold(index, k, c.keypoint_name, carrier, tuple(hand.values()))
    return None


def assignment_matrix(assign: Sequence[int], num_agents: int) -> np.ndarray:
    """The row-stochastic ``A in {0,1}^(K x M)`` with ``A[k, assign[k]] = 1``."""
    a = np.zeros((len(assign), num_agents), dtype=int)
    a[np.arange(len(assign)), np.asarray(assign, dtype=int)] = 1
    return a


def with_workspaces(task: TaskGraph, workspaces: Mapping[str, Workspace]) -> TaskGraph:
    """A copy of ``task`` whose agents carry the given workspaces (agent name -> workspace).

    Agents without an entry keep theirs; ``task`` itself is returned when ``workspaces`` is
    empty, so a world that knows none changes nothing.

    Raises:
        GocError: An entry names no agent of the task.
    """
    if not workspaces:
        return task
    unknown = sorted(set(workspaces) - set(task.agent_index))
    if unknown:
        raise GocError(
            f"workspaces for unknown agent(s) {unknown} of task {task.name!r}; "
            f"agents: {sorted(task.agent_index)}"
        )
    agents = tuple(
        dataclasses.replace(a, workspace=workspaces.get(a.name, a.workspace)) for a in task.agents
    )
    return dataclasses.replace(task, agents=agents)

"""Per-agent waypoint sequences and inter-agent timing tuples (paper Sec. III-C b).

A topologically ordered breadth-first traversal of the (sub)graph visits every node;
each agent acting at a visited node appends it to its path. Edges between nodes of
different agents become "less-than" tuples ``E<= = {(j_a, l_a, j_b, l_b)}`` and nodes
shared by several agents become synchronisation tuples ``E= = {(j_a, l_a, j_b, l_b)}``,
with ``l`` the 0-based index of the node in agent ``j``'s path.

An agent holds one object at a time: :func:`sequence_holds` orders the grasp-to-release
intervals of every agent with extra edges (release -> next grasp), or reports that no
order exists.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from goc_framework.model.graph import GraphCycleError, TaskGraph, topological_order

Tuple4 = tuple[int, int, int, int]

MAX_PERMUTED_INTERVALS = 5
"""Above this many intervals per agent, only the heuristic order is tried."""


@dataclass(frozen=True)
class AgentPaths:
    """The result of :func:`agent_paths`.

    Attributes:
        paths: Per agent, its node ids in visiting order.
        le: ``E<=`` tuples ``(j_a, l_a, j_b, l_b)``: ``t_{j_a}(l_a) <= t_{j_b}(l_b)``.
        eq: ``E=`` tuples: ``t_{j_a}(l_a) = t_{j_b}(l_b)``.
        order: The traversal order of all nodes.
    """

    paths: tuple[tuple[str, ...], ...]
    le: tuple[Tuple4, ...]
    eq: tuple[Tuple4, ...]
    order: tuple[str, ...]

    def index(self, agent: int, node: str) -> int:
        """``l``: the position of ``node`` in ``agent``'s path."""
        return self.paths[agent].index(node)


def agent_paths(
    nodes: Sequence[str],
    edges: Iterable[tuple[str, str]],
    actors: Mapping[str, Sequence[int]],
    num_agents: int,
) -> AgentPaths:
    """Traverse the graph breadth-first in topological order and split it by agent.

    Args:
        nodes: The (remaining) node ids; their order breaks ties.
        edges: ``(a, b)`` edges among ``nodes`` (extra ordering edges included).
        actors: Node id -> indices of the agents acting at it.
        num_agents: ``M``.

    Returns:
        Per-agent paths and the ``E<=`` / ``E=`` tuples. An ``E<=`` tuple is omitted when
        one agent's own path (plus ``E=``) already implies it: when ``j_a`` also acts at
        ``b`` or ``j_b`` also acts at ``a``.

    Raises:
        GraphCycleError: ``edges`` contain a cycle.
    """
    edge_list = list(edges)
    order = topological_order(list(nodes), edge_list)
    paths: list[list[str]] = [[] for _ in range(num_agents)]
    where: dict[tuple[int, str], int] = {}
    for v in order:
        for j in actors[v]:
            where[(j, v)] = len(paths[j])
            paths[j].append(v)
    le: list[Tuple4] = []
    for a, b in edge_list:
        for ja in actors[a]:
            for jb in actors[b]:
                if ja == jb or ja in actors[b] or jb in actors[a]:
                    continue
                row = (ja, where[(ja, a)], jb, where[(jb, b)])
                if row not in le:
                    le.append(row)
    eq: list[Tuple4] = []
    for v in order:
        js = list(actors[v])
        for ja, jb in itertools.pairwise(js):
            eq.append((ja, where[(ja, v)], jb, where[(jb, v)]))
    return AgentPaths(tuple(tuple(p) for p in paths), tuple(le), tuple(eq), order)


@dataclass(frozen=True)
class HoldInterval:
    """A remaining grasp-to-release stretch of one agent.

    Attributes:
        agent: The holder.
        first: The first remaining node of the stretch.
        last: Its last node (where the object is released).
        ongoing: Whether the object is held now (its grasp node is complete).
    """

    agent: int
    first: str
    last: str
    ongoing: bool


def hold_intervals(
    task: TaskGraph, remaining: Iterable[str], actors: Mapping[str, Sequence[int]]
) -> list[HoldInterval]:
    """The remaining hold stretches (maximal chains of ``hold`` edges) with their holders."""
    rem = set(remaining)
    # (edge, position of its carrier among the target's actors, the carrier's actor ref):
    # a node may pass on what two actors carry (a shared node), so chains go per carrier
    holds = [
        (e, i, task.nodes[e.target].actors[i])
        for e in task.edges
        if e.held_keypoints and e.target in rem
        for i in (task.hold_actor(e),)
    ]
    nxt = {(e.source, ref): e.target for e, _, ref in holds}
    has_pred = {(e.target, ref) for e, _, ref in holds}
    out = []
    for e, i, ref in holds:
        if (e.source, ref) in has_pred:
            continue
        ongoing = e.source not in rem
        first = e.target if ongoing else e.source
        last = e.target
        while (last, ref) in nxt:
            last = nxt[(last, ref)]
        out.append(HoldInterval(actors[e.target][i], first, last, ongoing))
    return out


def sequence_holds(
    task: TaskGraph,
    remaining: Sequence[str],
    edges: Sequence[tuple[str, str]],
    actors: Mapping[str, Sequence[int]],
) -> list[tuple[str, str]] | None:
    """Extra edges that make every agent finish one hold interval before the next begins.

    Per agent, intervals are tried in the order (ongoing first, then by topological rank)
    and, for a few intervals, in every other order until the graph with the extra edges
    ``last_i -> first_{i+1}`` stays acyclic.

    Args:
        task: The task graph.
        remaining: The remaining node ids ``R``.
        edges: The edges among ``R``.
        actors: Node id -> acting agents under the candidate assignment.

    Returns:
        The extra edges, or ``None`` when no order exists (the assignment is infeasible).
    """
    by_agent: dict[int, list[HoldInterval]] = {}
    for iv in hold_intervals(task, remaining, actors):
        by_agent.setdefault(iv.agent, []).append(iv)
    extra: list[tuple[str, str]] = []
    for ivs in by_agent.values():
        if len(ivs) < 2:
            continue
        ivs.sort(key=lambda iv: (not iv.ongoing, task.rank[iv.first]))
        found = None
        candidates = (
            itertools.permutations(ivs) if len(ivs) <= MAX_PERMUTED_INTERVALS else iter([ivs])
        )
        for perm in candidates:
            if sum(iv.ongoing for iv in perm[1:]):
                continue
            chain = [(p.last, q.first) for p, q in itertools.pairwise(perm)]
            if _acyclic(remaining, [*edges, *extra, *chain]):
                found = chain
                break
        if found is None:
            return None
        extra.extend(found)
    return extra


def _acyclic(nodes: Sequence[str], edges: Sequence[tuple[str, str]]) -> bool:
    try:
        topological_order(list(nodes), edges)
    except GraphCycleError:
        return False
    return True

"""A cheap cost model of assignments, for searching before any NLP is solved.

Each active subtask ``k`` is a *unit*: its remaining nodes in topological order, with a
representative position ``p(v)`` per node (the waypoint problem's heuristic initial point:
grasps at their keypoints, placements at their targets). An agent does its units one after
the other (a unit being carried comes first, the rest by topological rank), so its path
length is ``L_j = sum |p_next - p_prev|`` from its current position ``q0_j``. The model cost
of an assignment is ``sum_j L_j + balance * max_j L_j`` [m] (the balance term stands for
the makespan); each unit given to an agent that cannot reach it (a point outside its reach
sphere or its workspace, see :func:`~goc_framework.planning.assignment.reachability.reaches`)
adds ``UNREACHABLE``.
"""

from __future__ import annotations

import math
from collections.abc import Generator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from goc_framework.model.graph import TaskGraph
from goc_framework.planning.assignment.reachability import REACH_SLACK, reaches

UNREACHABLE = 1e3
"""Model cost of giving an agent a unit outside its reach [m]: large but finite, so that
local search can walk out of an infeasible start."""


@dataclass(frozen=True)
class Unit:
    """The remaining nodes of one subtask.

    Attributes:
        k: Subtask row of ``A``.
        nodes: Remaining node ids, in topological order.
        first: ``p`` of the first node [m].
        last: ``p`` of the last node [m].
        internal: Path length between its own nodes [m].
        key: Sort key of the unit in an agent's sequence ``(not ongoing, rank)``.
        reachable: ``(M,)`` which agents can reach every node of the unit.
    """

    k: int
    nodes: tuple[str, ...]
    first: np.ndarray
    last: np.ndarray
    internal: float
    key: tuple[bool, int]
    reachable: np.ndarray


class AssignmentCostModel:
    """Evaluates assignments in ``O(K)`` without building or solving any NLP.

    The hops an agent path can take (``|first_k - q0_j|`` and ``|first_k - last_i|``) are
    memoised, so a local search of many thousand evaluations costs table lookups.

    Args:
        task: The task graph.
        remaining: ``R``.
        q0: ``(M, 4)`` current configurations.
        positions: Node id -> representative position ``p(v)`` [m].
        balance: Weight of ``max_j L_j``.
    """

    def __init__(
        self,
        task: TaskGraph,
        remaining: Sequence[str],
        q0: np.ndarray,
        positions: Mapping[str, np.ndarray],
        balance: float = 0.5,
    ) -> None:
        self.task = task
        self.q0 = np.asarray(q0, float)[:, :3]
        self.balance = float(balance)
        rem = set(remaining)
        held_targets = {e.target for e in task.cut_edges(rem) if e.held_keypoints}
        by_k: dict[int, list[str]] = {}
        for v in remaining:
            for k in task.subtasks_of(task.nodes[v]):
                by_k.setdefault(k, []).append(v)
        self.units: dict[int, Unit] = {}
        for k, nodes in by_k.items():
            nodes.sort(key=task.rank.__getitem__)
            pts = np.array([positions[v][:3] for v in nodes])
            self.units[k] = Unit(
                k=k,
                nodes=tuple(nodes),
                first=pts[0],
                last=pts[-1],
                internal=float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()),
                key=(nodes[0] not in held_targets, task.rank[nodes[0]]),
                reachable=self._reachable(pts),
            )
        self._tabulate()

    def _tabulate(self) -> None:
        """Per ``(agent, unit)``, the penalty of an unreachable unit; an empty hop memo.

        Hops are computed on first use (:meth:`_hop`) and kept for the model's lifetime.
        """
        m = self.task.num_agents
        self._ends = [*(self.q0[j] for j in range(m))]
        self._end_of = {k: m + i for i, k in enumerate(self.units)}
        self._ends += [u.last for u in self.units.values()]
        self._hops: dict[tuple[int, int], float] = {}
        self._lengths: dict[tuple[int, frozenset[int]], float] = {}
        self._penalty = {
            (j, k): UNREACHABLE if not u.reachable[j] else 0.0
            for k, u in self.units.items()
            for j in range(m)
        }

    def _hop(self, end: int, k: int) -> float:
        """``|first_k - e|`` [m] for the path end ``e`` (agent ``end < M``, else a unit's last).

        Computed as ``np.linalg.norm`` of a 3-vector does (``sqrt(d . d)``), so the sums are
        bit-identical to evaluating the norms in place.
        """
        hop = self._hops.get((end, k))
        if hop is None:
            d = self.units[k].first - self._ends[end]
            hop = self._hops[(end, k)] = math.sqrt(float(d.dot(d)))
        return hop

    def _reachable(self, pts: np.ndarray) -> np.ndarray:
        """``(M,)`` which agents reach every point of ``pts`` (:func:`reaches`)."""
        return np.array([reaches(a, pts, REACH_SLACK) for a in self.task.agents], dtype=bool)

    @property
    def active(self) -> list[int]:
        """Subtask rows with remaining nodes."""
        return sorted(self.units)

    def agent_length(self, j: int, ks: Sequence[int]) -> float:
        """``L_j`` of agent ``j`` doing the units ``ks`` (plus penalties for unreachable ones).

        Memoised per ``(j, set(ks))`` for the model's lifetime: a local search asks for the
        same agent and unit set many times.
        """
        key = (j, frozenset(ks))
        length = self._lengths.get(key)
        if length is None:
            length = self._lengths[key] = self._agent_length(j, ks)
        return length

    def _agent_length(self, j: int, ks: Sequence[int]) -> float:
        units = sorted((self.units[k] for k in ks), key=lambda u: u.key)
        prev, total = j, 0.0
        for u in units:
            total += self._penalty[(j, u.k)]
            total += self._hop(prev, u.k) + u.internal
            prev = self._end_of[u.k]
        return total

    def forbid(self, j: int, k: int) -> None:
        """Count unit ``k`` as out of agent ``j``'s reach (an NLP found it so)."""
        unit = self.units.get(k)
        if unit is None or not unit.reachable[j]:
            return
        unit.reachable[j] = False
        self._penalty[(j, k)] = UNREACHABLE
        self._lengths = {key: v for key, v in self._lengths.items() if key[0] != j}

    def feasible(self, assign: Sequence[int]) -> bool:
        """Whether every unit's agent can reach it."""
        return all(u.reachable[assign[k]] for k, u in self.units.items())

    def lengths(self, assign: Sequence[int]) -> np.ndarray:
        """``(M,)`` path lengths ``L_j`` under ``assign``."""
        per_agent: list[list[int]] = [[] for _ in range(self.task.num_agents)]
        for k in self.units:
            per_agent[assign[k]].append(k)
        return np.array([self.agent_length(j, ks) for j, ks in enumerate(per_agent)])

    def combine(self, lengths: np.ndarray) -> float:
        """``sum_j L_j + balance * max_j L_j``."""
        return float(lengths.sum() + self.balance * lengths.max()) if lengths.size else 0.0

    def cost(self, assign: Sequence[int]) -> float:
        """The model cost of an assignment."""
        return self.combine(self.lengths(assign))

    def local_search(self, start: Sequence[int], free: Sequence[int]) -> tuple[list[int], float]:
        """Steepest descent over single moves (``k -> j``) and swaps of two subtasks.

        Only the two agents a move touches are re-evaluated.

        Returns:
            The local optimum and its cost.
        """
        steps = self.descend(start, free)
        while True:
            try:
                next(steps)
            except StopIteration as stop:
                return stop.value

    def descend(
        self, start: Sequence[int], free: Sequence[int]
    ) -> Generator[None, None, tuple[list[int], float]]:
        """:meth:`local_search` one improving move at a time.

        A generator that yields after every move it makes (each a scan of every single
        move and swap) and returns the local optimum and its cost, so that a caller can
        spread the descent over several cycles.
        """
        m = self.task.num_agents
        assign = list(start)
        per_agent: list[set[int]] = [set() for _ in range(m)]
        for k in self.units:
            per_agent[assign[k]].add(k)
        lengths = np.array([self.agent_length(j, sorted(per_agent[j])) for j in range(m)])
        best = self.combine(lengths)
        while True:
            move = self._best_move(assign, per_agent, lengths, free, best)
            if move is None:
                return assign, best
            best, changes, new_lengths = move
            for k, j in changes:
                per_agent[assign[k]].discard(k)
                per_agent[j].add(k)
                assign[k] = j
            lengths = new_lengths
            yield

    def _best_move(
        self,
        assign: list[int],
        per_agent: list[set[int]],
        lengths: np.ndarray,
        free: Sequence[int],
        incumbent: float,
    ) -> tuple[float, list[tuple[int, int]], np.ndarray] | None:
        m = self.task.num_agents
        found = None
        free = [k for k in free if k in self.units]
        for k in free:
            a = assign[k]
            for j in range(m):
                if j == a:
                    continue
                trial = lengths.copy()
                trial[a] = self.agent_length(a, sorted(per_agent[a] - {k}))
                trial[j] = self.agent_length(j, sorted(per_agent[j] | {k}))
                c = self.combine(trial)
                if c < incumbent - 1e-9:
                    incumbent, found = c, ([(k, j)], trial)
        for i, k1 in enumerate(free):
            for k2 in free[i + 1 :]:
                a, b = assign[k1], assign[k2]
                if a == b:
                    continue
                trial = lengths.copy()
                trial[a] = self.agent_length(a, sorted(per_agent[a] - {k1} | {k2}))
                trial[b] = self.agent_length(b, sorted(per_agent[b] - {k2} | {k1}))
                c = self.combine(trial)
                if c < incumbent - 1e-9:
                    incumbent, found = c, ([(k1, b), (k2, a)], trial)
        return None if found is None else (incumbent, found[0], found[1])

    def greedy(self, base: Sequence[int], free: Sequence[int]) -> list[int]:
        """Give the free subtasks, in topological order, each to the cheapest agent."""
        assign = list(base)
        free_set = {k for k in free if k in self.units}
        fixed = [k for k in self.units if k not in free_set]
        per_agent: list[list[int]] = [[] for _ in range(self.task.num_agents)]
        for k in fixed:
            per_agent[assign[k]].append(k)
        for k in sorted(free_set, key=lambda k: self.units[k].key):
            costs = []
            for j in range(self.task.num_agents):
                trial = [list(p) for p in per_agent]
                trial[j].append(k)
                costs.append(
                    self.combine(np.array([self.agent_length(i, p) for i, p in enumerate(trial)]))
                )
            j = int(np.argmin(costs))
            assign[k] = j
            per_agent[j].append(k)
        return assign

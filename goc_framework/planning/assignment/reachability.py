"""Which agent can get where: reach spheres, workspaces, and points a task pins.

An agent *reaches* a point ``p`` within a slack ``s`` [m] when ``p`` lies within
``reach + s`` of its ``base`` (where the task file gives both) and within ``s`` of its
:class:`~goc_framework.model.workspace.Workspace` (where the world gives one).

A remaining node *pins* a gripper position when no waypoint can move what fixes it:

- a ``grasp`` of a keypoint nobody carries before it: the gripper at the keypoint's observed
  position plus the grasp's offset;
- an ``at`` of a carried keypoint at a target nobody carries: the holder's gripper at
  ``target + offset - r_k`` (``r_k`` the keypoint's grasp offset);
- a ``distance`` with a ``max`` between a carried keypoint and one nobody carries: the
  holder's gripper within ``max`` of ``other - r_k``.

A pinned region (a point with its tolerance, a ball) further than :data:`PIN_SLACK` from
every allowed agent's reach makes the task infeasible as it stands (one agent does all of a
subtask's nodes, so it must reach each of them); :func:`unreachable_pin` finds the first
such node so that the planner can say so at once instead of stalling.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from goc_framework.model.constraints import At, Constraint, Distance, Grasp
from goc_framework.model.graph import Agent, Node, TaskGraph
from goc_framework.planning.assignment.candidates import free_subtasks

REACH_SLACK = 0.05
"""A point within ``reach + REACH_SLACK`` [m] of an agent's base, and within
``REACH_SLACK`` of its workspace, counts as reachable: the point stands for a region (a
node's tolerance, an offset), and a false "unreachable" would drop the only feasible
assignment from the solves while a false "reachable" only costs one NLP solve that fails."""


def excess(agent: Agent, p: np.ndarray) -> float:
    """How far [m] ``p`` lies outside ``agent``'s reach sphere and workspace (0: inside)."""
    q = np.asarray(p, dtype=float)[:3]
    out = 0.0
    if agent.base is not None and agent.reach is not None:
        out = max(out, float(np.linalg.norm(q - agent.base)) - agent.reach)
    if agent.workspace is not None:
        out = max(out, agent.workspace.excess(q))
    return out


def reaches(agent: Agent, points: np.ndarray, slack: float) -> bool:
    """Whether ``agent`` reaches every row of ``points`` (``(N, 3)`` [m]) within ``slack``.

    The reach sphere test is ``|p - base| <= reach + slack``, then every point is tested
    against the workspace with :meth:`~goc_framework.model.workspace.Workspace.contains`.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    base, reach = agent.base, agent.reach
    if base is not None and reach is not None:
        inside = np.linalg.norm(pts - base, axis=1) <= reach + slack
        if not bool(np.all(inside)):
            return False
    ws = agent.workspace
    return ws is None or all(ws.contains(p, slack) for p in pts)


PIN_SLACK = 0.01
"""How far [m] beyond a pinned region (a point with its tolerance, a ball) an agent's reach
must end before the node counts as unreachable: the waypoint problem holds every waypoint
inside the reach exactly, so a region further out than its own size cannot be planned; the
slack only absorbs rounding and a keypoint's estimate moving a little."""


@dataclass(frozen=True)
class Pin:
    """A remaining node that pins a gripper where none of its allowed agents reaches.

    Attributes:
        node: The node's id.
        point: ``(3,)`` the centre of the pinned region of the gripper [m].
        radius: The region's radius [m] (a tolerance, a ``distance``'s ``max``).
        agents: The agents allowed to act there (indices).
        excess: Per allowed agent, how far [m] ``point`` lies outside its reach.
        subtask: The subtask whose agent acts there (``""``: a static agent).
        earlier: The agents that reach this region but not an earlier pinned node of
            ``subtask`` (one agent does a subtask's nodes).
    """

    node: str
    point: np.ndarray
    radius: float
    agents: tuple[int, ...]
    excess: tuple[float, ...]
    subtask: str = ""
    earlier: tuple[int, ...] = ()

    def describe(self, task: TaskGraph) -> str:
        """The reason of the infeasibility, naming the node, the region and the agents."""
        p = ", ".join(f"{x:.3f}" for x in self.point)
        pairs = zip(self.agents, self.excess, strict=True)
        each = "; ".join(self._agent_text(task, j, e) for j, e in pairs)
        names = ", ".join(task.agents[j].name for j in self.agents)
        return (
            f"node {self.node!r} needs a gripper within {self.radius:.3f} m of ({p}) m, which "
            f"no agent allowed to do it ({names}) can reach: {each}"
        )

    def _agent_text(self, task: TaskGraph, j: int, gap: float) -> str:
        name = task.agents[j].name
        if j in self.earlier:
            return f"{name} reaches it but not an earlier node of subtask {self.subtask!r}"
        return f"{name}: {gap:.3f} m outside ({_region(task.agents[j])})"


def _region(agent: Agent) -> str:
    parts = []
    if agent.base is not None and agent.reach is not None:
        parts.append(f"reach {agent.reach:.3f} m around {np.round(agent.base, 3).tolist()}")
    if agent.workspace is not None:
        parts.append(f"workspace {agent.workspace.describe()}")
    return " and ".join(parts)


def unreachable_pin(
    task: TaskGraph,
    remaining: Sequence[str],
    assign: Sequence[int],
    keypoints: Mapping[str, np.ndarray],
    offsets: Mapping[str, np.ndarray],
) -> Pin | None:
    """The first remaining node (topological order) whose pinned region no allowed agent reaches.

    A subtask is done by one agent, so the agents allowed at a pinned node of a subtask are
    those that also reach every earlier pinned node of it.

    Args:
        task: The task graph (its agents carry the workspaces).
        remaining: ``R``.
        assign: The current assignment (agent per subtask); a subtask with progress stays
            with its agent, a free one may go to any agent.
        keypoints: Observed keypoint positions [m].
        offsets: Grasp offsets ``r_k`` of the keypoints held now [m].

    Returns:
        The pin, or ``None`` when every pinned region is reachable (or nothing is pinned).
    """
    if not any(_bounded(a) for a in task.agents):
        return None
    rem = [v for v in task.order if v in set(remaining)]
    carried = _carried(task, rem)
    held = _held_now(task, rem)
    offsets = {k: r for k, r in offsets.items() if k in held}
    _, locked = free_subtasks(task, rem)
    able: dict[str, set[int]] = {}
    for v in rem:
        node = task.nodes[v]
        for c in node.constraints:
            found = _pinned(task, node, c, carried, keypoints, offsets)
            if found is None:
                continue
            point, actor, radius = found
            pin = _check(task, node, actor, point, radius, assign, locked, able)
            if pin is not None:
                return pin
    return None


def _check(
    task: TaskGraph,
    node: Node,
    actor: int,
    point: np.ndarray,
    radius: float,
    assign: Sequence[int],
    locked: set[int],
    able: dict[str, set[int]],
) -> Pin | None:
    """The pin of one pinned region, or ``None``; narrows ``able`` of the node's subtask."""
    ref = node.actors[actor]
    allowed = _allowed(task, node, actor, assign, locked)
    gaps = tuple(excess(task.agents[j], point) for j in allowed)
    reach = {j for j, e in zip(allowed, gaps, strict=True) if e <= radius + PIN_SLACK}
    ok = reach
    if ref.kind == "subtask":
        ok = reach & able.get(ref.name, set(allowed))
        able[ref.name] = ok
    if ok or not allowed:
        return None
    subtask = ref.name if ref.kind == "subtask" else ""
    return Pin(node.id, point, radius, allowed, gaps, subtask, tuple(sorted(reach)))


def _bounded(agent: Agent) -> bool:
    return agent.workspace is not None or (agent.base is not None and agent.reach is not None)


def _carried(task: TaskGraph, rem: Sequence[str]) -> dict[str, dict[str, int]]:
    """Keypoint -> remaining node it is carried into -> position of its holder among the actors."""
    rset = set(rem)
    out: dict[str, dict[str, int]] = {}
    for e in task.edges:
        if e.target in rset:
            for k in e.held_keypoints:
                out.setdefault(k, {})[e.target] = task.hold_actor(e)
    return out


def _held_now(task: TaskGraph, rem: Sequence[str]) -> set[str]:
    """Keypoints held now: on a hold edge from a completed node into a remaining one.

    Only their offsets are measured; a keypoint grasped later is planned with its grasp's
    offset, whatever offset it had under an earlier holder.
    """
    rset = set(rem)
    return {
        k for e in task.edges if e.source not in rset and e.target in rset for k in e.held_keypoints
    }


def _fixed(task: TaskGraph, k: str, v: str, carried: Mapping[str, Mapping[str, int]]) -> bool:
    """Whether keypoint ``k`` is where it is observed at node ``v`` (no remaining node moves it)."""
    into = carried.get(k, {})
    return v not in into and not any(u in task.ancestors[v] for u in into)


def _pinned(
    task: TaskGraph,
    node: Node,
    c: Constraint,
    carried: Mapping[str, Mapping[str, int]],
    keypoints: Mapping[str, np.ndarray],
    offsets: Mapping[str, np.ndarray],
) -> tuple[np.ndarray, int, float] | None:
    """``(centre [m], actor position, radius [m])`` of the gripper region ``c`` pins, if any.

    A per-axis tolerance ``tol`` is a box inside the ball of radius ``sqrt(3) tol``.
    """
    v = node.id
    if isinstance(c, Grasp):
        k = c.keypoint_name
        if k in keypoints and _fixed(task, k, v, carried):
            point = np.asarray(keypoints[k], float) + c.offset
            return point, c.actor_index, float(np.sqrt(3.0) * c.tol)
    elif isinstance(c, At):
        found = _carried_to(task, c.keypoint_name, c.target, v, carried, keypoints, offsets)
        if found is not None:
            return found[0] + c.offset, found[1], float(np.sqrt(3.0) * c.tol)
    elif isinstance(c, Distance) and c.max is not None:
        for k, t in ((c.keypoint_name, c.other), (c.other, c.keypoint_name)):
            found = _carried_to(task, k, t, v, carried, keypoints, offsets)
            if found is not None:
                return found[0], found[1], float(c.max)
    return None


def _carried_to(
    task: TaskGraph,
    k: str,
    t: str,
    v: str,
    carried: Mapping[str, Mapping[str, int]],
    keypoints: Mapping[str, np.ndarray],
    offsets: Mapping[str, np.ndarray],
) -> tuple[np.ndarray, int] | None:
    """Where the holder's gripper is when ``k`` (carried into ``v``) is at the fixed ``t``.

    Returns:
        ``(t - r_k [m], the holder's position among the actors)``, or ``None`` when ``k``
        is not carried into ``v`` or ``t`` is not fixed there.
    """
    holder = carried.get(k, {}).get(v)
    if holder is None or t not in keypoints or not _fixed(task, t, v, carried):
        return None
    r_k = offsets.get(k)
    if r_k is None:
        r_k = -_grasp_offset(task, k)
    return np.asarray(keypoints[t], float) - np.asarray(r_k, float), holder


def _grasp_offset(task: TaskGraph, k: str) -> np.ndarray:
    for node in task.nodes.values():
        for c in node.constraints:
            if isinstance(c, Grasp) and c.keypoint_name == k:
                return c.offset
    return np.zeros(3)


def _allowed(
    task: TaskGraph, node: Node, actor: int, assign: Sequence[int], locked: set[int]
) -> tuple[int, ...]:
    """The agents that may be the ``actor``-th actor of ``node``."""
    ref = node.actors[actor]
    if ref.kind == "agent":
        return (task.agent_index[ref.name],)
    k = task.subtask_index[ref.name]
    if k in locked:
        return (int(assign[k]),)
    return tuple(range(task.num_agents))


PIN_MOVED = 1e-3
"""A :class:`PinMonitor` checks again when a keypoint its last check read moved more than
this [m] (far inside :data:`PIN_SLACK`)."""


class _Reads(Mapping[str, np.ndarray]):
    """A keypoint mapping that notes which keys were read."""

    def __init__(self, inner: Mapping[str, np.ndarray]) -> None:
        self.inner = inner
        self.read: set[str] = set()

    def __getitem__(self, key: str) -> np.ndarray:
        self.read.add(key)
        return self.inner[key]

    def __contains__(self, key: object) -> bool:
        if isinstance(key, str):
            self.read.add(key)
        return key in self.inner

    def __iter__(self) -> Iterator[str]:
        return iter(self.inner)

    def __len__(self) -> int:
        return len(self.inner)


class PinMonitor:
    """:func:`unreachable_pin` once per change of what it depends on (the hot path's form).

    The check is run again when ``R``, the assignment or the set of held keypoints changed,
    when a grasp offset changed, or when a keypoint the last check read moved more than
    :data:`PIN_MOVED` (or appeared or vanished); otherwise the last verdict stands. At
    (50, 10) the check costs about as much as a warm waypoint solve.
    """

    def __init__(self) -> None:
        self._key: tuple[object, ...] | None = None
        self._seen: dict[str, np.ndarray | None] = {}
        self._offsets: dict[str, np.ndarray] = {}
        self._verdict: Pin | None = None
        self.checks = 0
        """How many times the check ran."""

    def check(
        self,
        task: TaskGraph,
        remaining: Sequence[str],
        assign: Sequence[int],
        keypoints: Mapping[str, np.ndarray],
        offsets: Mapping[str, np.ndarray],
    ) -> Pin | None:
        """:func:`unreachable_pin` of these arguments (its last verdict while they hold)."""
        key = (tuple(remaining), tuple(int(a) for a in assign), tuple(sorted(offsets)))
        if key == self._key and self._holds(keypoints, offsets):
            return self._verdict
        reads = _Reads(keypoints)
        self._verdict = unreachable_pin(task, remaining, assign, reads, offsets)
        self._key = key
        self._seen = {
            k: (np.array(keypoints[k], float) if k in keypoints else None) for k in reads.read
        }
        self._offsets = {k: np.array(r, float) for k, r in offsets.items()}
        self.checks += 1
        return self._verdict

    def _holds(
        self, keypoints: Mapping[str, np.ndarray], offsets: Mapping[str, np.ndarray]
    ) -> bool:
        """Whether the keypoints read and the offsets are where the last check saw them."""
        for k, r in offsets.items():
            if not np.array_equal(np.asarray(r, float), self._offsets[k]):
                return False
        for k, seen in self._seen.items():
            now = keypoints.get(k)
            if (now is None) != (seen is None):
                return False
            moved = now is not None and seen is not None and _moved(now, seen)
            if moved:
                return False
        return True


def _moved(now: np.ndarray, seen: np.ndarray) -> bool:
    """Whether a keypoint is further than :data:`PIN_MOVED` [m] (per axis) from ``seen``."""
    return float(np.max(np.abs(np.asarray(now, float) - seen))) > PIN_MOVED


__all__ = [
    "PIN_MOVED",
    "PIN_SLACK",
    "REACH_SLACK",
    "Pin",
    "PinMonitor",
    "excess",
    "reaches",
    "unreachable_pin",
]

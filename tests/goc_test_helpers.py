"""Helpers shared by the framework's tests and the plugins' tests (``plugins/*/tests/``).

``tests/`` is on ``sys.path`` in every pytest run (``pythonpath`` in pyproject.toml), so a
plugin's test imports these as ``from goc_test_helpers import ...`` even when only
``plugins/`` is collected. (Not ``from conftest import ...``: every test directory may have a
``conftest.py``, and which one that name finds depends on the order of collection.)
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np

from goc_framework.interfaces.planner import Clocks
from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import Agent, KeypointSpec, TaskGraph


def observe(q, keypoints, t=0.0, qd=None, closed=None) -> Observation:
    q = np.atleast_2d(np.asarray(q, float))
    return Observation(
        t=t,
        q=q,
        qd=np.zeros_like(q) if qd is None else np.asarray(qd, float),
        gripper_closed=np.zeros(len(q), bool) if closed is None else np.asarray(closed),
        keypoints={k: np.asarray(v, float) for k, v in keypoints.items()},
    )


class Recording:
    """Wraps a world and keeps every observation (to test motion, not bookkeeping)."""

    def __init__(self, world):
        self.world = world
        self.observations = []

    def reset(self, task, seed):
        obs = self.world.reset(task, seed)
        self.observations = [obs]
        return obs

    def step(self, command):
        obs = self.world.step(command)
        self.observations.append(obs)
        return obs

    def __getattr__(self, name):
        return getattr(self.world, name)


# -------------------------------------------------- hand-made scenes of the kinematic world
SIZE = 0.05
LEFT = Agent("left", base=np.array([0.0, -0.6, 0.0]))
RIGHT = Agent("right", base=np.array([0.0, 0.6, 0.0]))


def cube(
    x: float, y: float, z: float = 0.0, size: Any = SIZE, jitter: float = 0.0, kind: str = "cube"
) -> dict[str, Any]:
    return {"kind": kind, "size": size, "position": [x, y, z], "jitter": jitter}


def make_task(
    objects: dict[str, Any] | None,
    *,
    goal: tuple = (),
    agents: tuple[Agent, ...] = (LEFT, RIGHT),
    keypoints: dict[str, KeypointSpec] | None = None,
) -> TaskGraph:
    if keypoints is None:
        keypoints = {n: KeypointSpec(n, object=n) for n in objects or {}}
    scene = {"objects": objects} if objects is not None else {}
    return TaskGraph(
        name="test",
        agents=agents,
        keypoints=keypoints,
        subtasks=(),
        nodes={},
        edges=(),
        scene=scene,
        goal=goal,
    )


# -------------------------------------------------- path lengths of pick-and-place episodes
ROOT3 = float(np.sqrt(3.0))
"""A per-axis tolerance ``tol`` allows a distance of up to ``sqrt(3) tol``."""
HOLD_MARGIN = 0.005
"""How far beyond its hold tolerance a carried keypoint may drift before a planner
backtracks (``planner.backtrack_epsilon``) [m]."""


def travelled(observations: Sequence[Observation]) -> float:
    """The summed straight-line steps of every gripper between consecutive observations [m]."""
    q = np.array([np.asarray(o.q, float)[:, :3] for o in observations])
    return float(np.linalg.norm(np.diff(q, axis=0), axis=2).sum())


def least_path_length(task: TaskGraph, first: Observation, events: Sequence[Any]) -> float:
    """A lower bound of the grippers' path length in a pick-and-place episode [m].

    Each agent starts where ``first`` shows it and, in the order of the progress events
    naming it, reaches the point of each node, within a radius the task's tolerances allow:

    - a grasp: its keypoint where ``first`` shows it, plus the grasp's offset, within
      ``sqrt(3) tol`` of the grasp;
    - a placement (``at``, ``above``): where its keypoint ends up (its target's end point
      plus the offset, down to a fixed point) plus the grasp's offset, within the placement
      tolerances along that chain, the grasp's, and the hold's plus :data:`HOLD_MARGIN`.

    From one point to the next it travels at least their distance less both radii.

    Args:
        task: The task (grasp, hold, ``at`` and ``above`` constraints; the episode has no
            backtracks and nothing moves an object before its grasp).
        first: The episode's first observation (the world's, before any motion).
        events: The episode's events, in order.
    """
    grasp: dict[str, tuple[np.ndarray, float]] = {}  # keypoint -> (offset, radius)
    place: dict[str, tuple[str, np.ndarray, float]] = {}  # keypoint -> (target, offset, radius)
    hold: dict[str, float] = {}
    for node in task.nodes.values():
        for c in node.constraints:
            if c.type_name == "grasp":
                grasp[c.keypoint_name] = (np.asarray(c.offset, float), ROOT3 * c.tol)
            elif c.type_name in ("at", "above"):
                place[c.keypoint_name] = (c.target, np.asarray(c.offset, float), ROOT3 * c.tol)
    for e in task.edges:
        for c in e.constraints:
            if c.type_name == "hold":
                hold[c.keypoint_name] = c.tol + HOLD_MARGIN

    def final(k: str) -> tuple[np.ndarray, float]:
        """Where keypoint ``k`` ends up, and within what distance of it."""
        spec = task.keypoints[k]
        if spec.position is not None:
            return np.asarray(spec.position, float), 0.0
        target, offset, radius = place[k]
        end, within = final(target)
        return end + offset, within + radius

    def point(node_id: str) -> tuple[np.ndarray, float] | None:
        for c in task.nodes[node_id].constraints:
            k = getattr(c, "keypoint_name", "")
            if c.type_name == "grasp":
                return np.asarray(first.keypoints[k], float) + grasp[k][0], grasp[k][1]
            if c.type_name in ("at", "above"):
                end, within = final(k)
                return end + grasp[k][0], within + grasp[k][1] + hold.get(k, 0.0)
        return None

    total = 0.0
    for j in range(task.num_agents):
        points = [(np.asarray(first.q, float)[j, :3], 0.0)]
        for e in events:
            mine = e["type"] == "progress" and j in e["agents"]
            if mine and (p := point(e["node"])) is not None:
                points.append(p)
        for (a, ra), (b, rb) in itertools.pairwise(points):
            total += max(float(np.linalg.norm(b - a)) - ra - rb, 0.0)
    return total


TICK_S = 2.0**-10
"""The unit of every virtual charge [s] (about 1 ms): a binary fraction, so that sums and
differences of charges are exact in floating point and the tests compare with ``==``."""


class VirtualClock:
    """Wall and CPU clocks that advance only when a test's fake work says so.

    Attributes:
        wall_s: The wall clock's reading [s].
        cpu_s: The CPU clock's reading [s].
    """

    def __init__(self) -> None:
        self.wall_s = 0.0
        self.cpu_s = 0.0

    def wall(self) -> float:
        """The wall clock [s]."""
        return self.wall_s

    def cpu(self) -> float:
        """The CPU clock [s]."""
        return self.cpu_s

    def work(self, seconds: float) -> None:
        """Busy work of ``seconds`` [s]: both clocks advance."""
        self.cpu_s += seconds
        self.wall_s += seconds

    def wait(self, seconds: float) -> None:
        """A wait of ``seconds`` [s] (a sleep, I/O): only the wall clock advances."""
        self.wall_s += seconds

    @property
    def clocks(self) -> Clocks:
        """These clocks, for a planner's ``clocks`` argument."""
        return Clocks(wall=self.wall, cpu=self.cpu)

"""Helpers shared by the framework's tests and the plugins' tests (``plugins/*/tests/``).

``tests/`` is on ``sys.path`` in every pytest run (``pythonpath`` in pyproject.toml), so a
plugin's test imports these as ``from goc_test_helpers import ...`` even when only
``plugins/`` is collected. (Not ``from conftest import ...``: every test directory may have a
``conftest.py``, and which one that name finds depends on the order of collection.)
"""

from __future__ import annotations

from typing import Any

import numpy as np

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

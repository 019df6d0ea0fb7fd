"""A task that pins a point no allowed agent reaches ends in an infeasibility event at once.

The event names the node and the agents, instead of the planner stalling until its patience
or the time limit runs out.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from goc_framework import load_task, registry
from goc_framework.experiments.episode import run_episode
from goc_framework.interfaces.events import Infeasible
from goc_framework.model.graph import with_workspaces
from goc_framework.model.workspace import Workspace
from goc_framework.mpc.planner import GocMpcPlanner
from goc_framework.perception.sources import GroundTruth
from goc_framework.planning.assignment.reachability import unreachable_pin

AGENTS = [
    {"name": "left", "base": [0.0, -0.6, 0.0], "reach": 0.85},
    {"name": "right", "base": [0.0, 0.6, 0.0], "reach": 0.85},
]


def _move_task(cube: list[float], goal: list[float]) -> dict[str, Any]:
    """Move one cube (at ``cube``, no jitter) to ``goal``; either agent may do it."""
    return {
        "name": "reach_test",
        "agents": AGENTS,
        "scene": {"objects": {"box": {"kind": "cube", "size": 0.04, "position": cube}}},
        "keypoints": {"box": {"object": "box"}, "goal": {"position": goal}},
        "subtasks": ["move"],
        "nodes": [
            {
                "id": "grasp",
                "subtask": "move",
                "constraints": [{"type": "grasp", "keypoint": "box"}],
            },
            {
                "id": "place",
                "subtask": "move",
                "constraints": [
                    {"type": "at", "keypoint": "box", "target": "goal", "tol": 0.01},
                    {"type": "release", "keypoint": "box"},
                ],
            },
        ],
        "edges": [
            {"from": "grasp", "to": "place", "constraints": [{"type": "hold", "keypoint": "box"}]}
        ],
    }


def _episode(task: dict[str, Any]) -> Any:
    planner = GocMpcPlanner(
        registry.create("waypoint", "slsqp"),
        registry.create("timing", "varpro"),
        registry.create("horizon", "piqp"),
    )
    world = registry.create("env", "kinematic")
    return run_episode(world, GroundTruth(), planner, load_task(task), 0, 10.0)


def _infeasible(result: Any) -> list[Any]:
    return [e for e in result.events if e["type"] == Infeasible.type]


def test_an_unreachable_grasp_ends_the_episode_naming_node_and_agents() -> None:
    result = _episode(_move_task([1.6, 0.0, 0.02], [0.0, 0.0, 0.02]))
    events = _infeasible(result)
    assert len(events) == 1
    ev = events[0]
    assert ev["node"] == "grasp" and ev["agents"] == [0, 1]
    assert "'grasp'" in ev["reason"] and "left" in ev["reason"] and "right" in ev["reason"]
    assert ev["t"] <= 0.1  # at once, not after the planner's patience
    assert result.metrics["planner_status"] == "infeasible"
    assert not result.metrics["success"]
    assert "'grasp'" in result.metrics["reason"]


def test_a_reachable_task_is_not_refused() -> None:
    result = _episode(_move_task([0.1, -0.25, 0.02], [0.0, 0.0, 0.02]))
    assert not _infeasible(result)
    assert result.metrics["success"]


def test_one_agent_must_reach_every_pinned_node_of_its_subtask() -> None:
    # right reaches the cube, left the goal: neither does the whole subtask
    task = load_task(_move_task([0.0, 0.7, 0.02], [0.0, -0.7, 0.02]))
    kps = {"box": np.array([0.0, 0.7, 0.02]), "goal": np.array([0.0, -0.7, 0.02])}
    pin = unreachable_pin(task, ("grasp", "place"), (0,), kps, {})
    assert pin is not None and pin.node == "place" and pin.agents == (0, 1)
    assert pin.earlier == (0,)
    text = pin.describe(task)
    assert "left reaches it but not an earlier node of subtask 'move'" in text
    assert "right:" in text


def test_a_world_workspace_makes_a_pinned_point_unreachable() -> None:
    task = load_task(_move_task([0.3, 0.0, 0.02], [0.0, 0.0, 0.02]))
    kps = {"box": np.array([0.3, 0.0, 0.02]), "goal": np.array([0.0, 0.0, 0.02])}
    assert unreachable_pin(task, ("grasp", "place"), (0,), kps, {}) is None
    small = Workspace(centre=np.array([0.0, -0.6, 0.0]), r_max=0.3)
    bounded = with_workspaces(task, {"left": small, "right": small})
    pin = unreachable_pin(bounded, ("grasp", "place"), (0,), kps, {})
    assert pin is not None and pin.node == "grasp" and pin.agents == (0, 1)
    assert "workspace shell" in pin.describe(bounded)

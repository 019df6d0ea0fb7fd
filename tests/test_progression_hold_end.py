"""A graph that ends with an object held keeps its holder's gripper closed once it is done."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from goc_test_helpers import observe

from goc_framework import registry
from goc_framework.experiments.episode import run_episode
from goc_framework.model.graph import TaskGraph
from goc_framework.model.task_file import parse_task
from goc_framework.mpc.planner import GocMpcPlanner
from goc_framework.mpc.progression import end_holds, grippers_closed, holders, settle_offsets
from goc_framework.perception.sources import GroundTruth

GOAL = [0.25, 0.0, 0.15]


def pick_and_hold(release: bool = False) -> dict[str, Any]:
    """One arm lifts a cube to a goal in the air and holds it there (or lets go there)."""
    final: list[dict[str, Any]] = [{"type": "at", "keypoint": "box", "target": "goal", "tol": 0.01}]
    if release:
        final.append({"type": "release", "keypoint": "box"})
    return {
        "name": "pick_and_hold",
        "agents": [{"name": "arm", "base": [-0.4, 0.0, 0.0]}],
        "scene": {"objects": {"box": {"kind": "cube", "size": 0.04, "position": [0.0, 0.0, 0.02]}}},
        "keypoints": {"box": {"object": "box"}, "goal": {"position": GOAL}},
        "nodes": [
            {"id": "grasp", "agent": "arm", "constraints": [{"type": "grasp", "keypoint": "box"}]},
            {"id": "hold", "agent": "arm", "constraints": final},
        ],
        "edges": [
            {"from": "grasp", "to": "hold", "constraints": [{"type": "hold", "keypoint": "box"}]}
        ],
        "goal": [{"type": "at", "keypoint": "box", "target": "goal", "tol": 0.02}],
    }


def _closed(task: TaskGraph, remaining: set[str]) -> bool:
    return bool(grippers_closed(task, remaining, (0,))[0])


def test_final_hold_keeps_the_gripper_closed_after_the_graph_is_done() -> None:
    task = parse_task(pick_and_hold())
    assert not _closed(task, {"grasp", "hold"})
    assert _closed(task, {"hold"})
    assert _closed(task, set())  # done: the cube stays in the hand
    assert [e.target for e in end_holds(task, set())] == ["hold"]
    assert holders(task, set(), (0,)) == {"box": 0}


def test_final_release_opens_the_gripper_after_the_graph_is_done() -> None:
    task = parse_task(pick_and_hold(release=True))
    assert _closed(task, {"hold"})
    assert not _closed(task, set())
    assert end_holds(task, set()) == []
    assert holders(task, set(), (0,)) == {}


def test_a_hold_into_a_node_with_successors_ends_with_it() -> None:
    data = pick_and_hold()
    data["nodes"].append(
        {"id": "touch", "agent": "arm", "constraints": [{"type": "grasp", "keypoint": "goal"}]}
    )
    data["edges"].append({"from": "hold", "to": "touch"})
    task = parse_task(data)
    assert not _closed(task, {"touch"})  # "hold" is not final: the graph goes on
    assert _closed(task, set()) is False


@pytest.mark.slow
def test_kinematic_episode_ends_holding_the_cube_still_at_the_goal() -> None:
    task = parse_task(pick_and_hold())
    world = registry.create("env", "kinematic")
    planner = GocMpcPlanner(
        registry.create("waypoint", "slsqp"),
        registry.create("timing", "varpro"),
        registry.create("horizon", "piqp"),
    )
    result = run_episode(world, GroundTruth(), planner, task, 0, 30.0)
    assert result.metrics["planner_status"] == "done", result.metrics["reason"]
    assert world.held_by["box"] == 0
    verdict = world.evaluate()  # fails on the held cube, but the goal holds
    assert max(verdict.info["violations"].values()) == 0.0


def test_a_released_grasp_offset_stops_following_its_gripper() -> None:
    """A cube handed over keeps the offset it had when released (the next grasp records anew)."""
    r = np.array([0.0, 0.0, -0.005])
    offsets, settling = {"box": r.copy()}, {"box": (0, float("inf"), r.copy(), False)}
    cube = [0.0, 0.0, 0.02]
    held = observe([[0.0, 0.0, 0.03, 0.0]], {"box": cube}, t=1.0, closed=[True])
    settle_offsets(held, offsets, settling)
    np.testing.assert_allclose(offsets["box"], [0.0, 0.0, -0.01])  # settles while held
    assert settling["box"][3]  # its gripper seen closed
    rising = observe([[0.0, 0.0, 0.04, 0.0]], {"box": cube}, t=1.05, closed=[False])
    settle_offsets(rising, offsets, settling)
    assert settling == {}
    np.testing.assert_allclose(offsets["box"], [0.0, 0.0, -0.01])

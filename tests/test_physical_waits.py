"""Planner behaviour in worlds of bodies (``approach_height > 0``), in the kinematic world.

These are the cases ManiSkill's own envs run into: a cube put down a few centimetres from
where it was picked up, and an arm waiting with a cube beside the goal another arm must
place on.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from goc_framework import load_task, registry
from goc_framework.experiments.episode import run_episode
from goc_framework.mpc.planner import GocMpcPlanner
from goc_framework.perception.sources import GroundTruth

pytestmark = pytest.mark.slow

H = 0.06

NUDGE = """
name: nudge
agents:
  - {name: arm, base: [0.0, -0.6, 0.0], reach: 0.85}
scene:
  objects:
    box: {kind: cube, size: 0.04, position: [0.0, 0.0, 0.02]}
keypoints:
  box:  {object: box}
  spot: {position: [0.03, 0.0, 0.02]}
subtasks: [move]
nodes:
  - {id: grasp, subtask: move, constraints: [{type: grasp, keypoint: box}]}
  - {id: place, subtask: move, constraints: [{type: at, keypoint: box, target: spot, tol: 0.005},
                                             {type: release, keypoint: box}]}
edges:
  - {from: grasp, to: place, constraints: [{type: hold, keypoint: box}]}
"""

HANDOVER = """
name: clear_the_goal
agents:
  - {name: left,  base: [0.0, -0.6, 0.0], reach: 0.75}
  - {name: right, base: [0.0,  0.6, 0.0], reach: 0.75}
scene:
  objects:
    top:    {kind: cube, size: 0.04, position: [0.0, -0.22, 0.02]}
    bottom: {kind: cube, size: 0.04, position: [0.0,  0.30, 0.02]}
keypoints:
  top:    {object: top}
  bottom: {object: bottom}
  goal:   {position: [0.0, -0.14, 0.02]}
subtasks: [move_top, move_bottom]
nodes:
  - {id: grasp_top, subtask: move_top, constraints: [{type: grasp, keypoint: top}]}
  - {id: grasp_bottom, subtask: move_bottom, constraints: [{type: grasp, keypoint: bottom}]}
  - id: place_bottom
    subtask: move_bottom
    constraints:
      - {type: at, keypoint: bottom, target: goal, tol: 0.01}
      - {type: release, keypoint: bottom}
  - id: place_top
    subtask: move_top
    constraints:
      - {type: above, keypoint: top, target: bottom, height: 0.04, tol: 0.01}
      - {type: release, keypoint: top}
edges:
  - {from: grasp_top, to: place_top, constraints: [{type: hold, keypoint: top}]}
  - {from: grasp_bottom, to: place_bottom, constraints: [{type: hold, keypoint: bottom}]}
  - {from: place_bottom, to: place_top}
"""


def run(tmp_path: Path, text: str, **options: float):
    path = tmp_path / "task.yaml"
    path.write_text(text)
    task = load_task(str(path))
    planner = GocMpcPlanner(
        registry.create("waypoint", "slsqp"),
        registry.create("timing", "varpro"),
        registry.create("horizon", "piqp"),
        approach_height=H,
        **options,
    )
    world = registry.create("env", "kinematic")
    observations = []

    def keep(_world, obs):
        observations.append(obs)

    result = run_episode(world, GroundTruth(), planner, task, 0, 30.0, on_observation=keep)
    assert planner.mpc is not None
    return result, observations, task, planner.mpc.clearance_m


def test_a_box_put_down_beside_where_it_was_picked_up_is_placed(tmp_path: Path) -> None:
    result, observations, _, _ = run(tmp_path, NUDGE)
    m = result.metrics
    assert m["success"], m["reason"]
    done = {e["node"]: e["t"] for e in result.events if e["type"] == "progress"}
    grasped = next(o for o in observations if o.t >= done["grasp"] - 1e-9)
    after = [o for o in observations if done["grasp"] <= o.t <= done["place"]]
    # one lift to the approach height, then down once: the gripper's height goes up and
    # down, never up again before the release (it would oscillate between lift and column)
    z = np.array([o.q[0, 2] for o in after])
    top = int(np.argmax(z))
    assert z[top] >= grasped.q[0, 2] + H - 0.005
    assert np.all(np.diff(z[top:]) <= 1e-6)


def test_an_arm_waiting_beside_the_goal_backs_off_for_the_one_it_waits_for(
    tmp_path: Path,
) -> None:
    result, observations, _, clearance = run(tmp_path, HANDOVER, clearance=0.15)
    m = result.metrics
    assert m["success"], m["reason"]
    done = {e["node"]: e for e in result.events if e["type"] == "progress"}
    (waiter,) = done["grasp_top"]["agents"]
    assert done["place_bottom"]["agents"] != [waiter]  # the other arm puts the bottom box
    # while the other arm places the bottom box on the goal, the waiting one (holding the
    # top box it grasped 8 cm from the goal; the reaches leave each box to one arm) waits
    # at least the clearance away from it
    goal = np.array([0.0, -0.14, 0.02])
    waiting = [
        o for o in observations if done["grasp_top"]["t"] + 2.0 <= o.t <= done["place_bottom"]["t"]
    ]
    assert waiting
    gap = min(float(np.linalg.norm(o.q[waiter, :3] - goal)) for o in waiting[-10:])
    assert gap >= clearance - 0.01

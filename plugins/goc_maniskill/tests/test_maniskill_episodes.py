"""Whole ManiSkill episodes with GoC-MPC: success is the env's own evaluate()."""

from __future__ import annotations

import pytest

from goc_framework import load_task, registry
from goc_framework.experiments.episode import Disturbance, run_episode
from goc_framework.mpc.planner import GocMpcPlanner
from goc_framework.perception.sources import GroundTruth

pytestmark = pytest.mark.slow


def _planner():
    return GocMpcPlanner(
        registry.create("waypoint", "sqp"),
        registry.create("timing", "varpro"),
        registry.create("horizon", "piqp"),
    )


def episode(task, seed=0, max_time=40.0, disturbance=None, **world):
    planner = _planner()
    env = registry.create("env", "maniskill", **world)
    try:
        result = run_episode(
            env,
            GroundTruth(),
            planner,
            load_task(task),
            seed,
            max_time,
            [disturbance] if disturbance else [],
        )
        verdict = env.evaluate()
    finally:
        env.close()
    return result, verdict


@pytest.mark.parametrize("seed", [0, 1])
def test_block_stacking_succeeds(seed):
    result, verdict = episode("block_stacking", seed)
    assert result.metrics["success"], result.metrics["reason"]
    assert verdict.success and verdict.info["goal_holds"] and verdict.info["released"]


def test_knock_out_recovers_by_regrasping():
    dist = Disturbance(kind="knock_out", after_node="grasp", delay=0.5)
    result, _verdict = episode("block_stacking", 0, max_time=60.0, disturbance=dist)
    m = result.metrics
    assert m["success"], m["reason"]
    knocked = [e for e in result.events if e.get("type") == "disturbance"]
    assert knocked and knocked[0]["applied"]
    backtracks = [e for e in result.events if e["type"] == "backtrack"]
    assert backtracks and all(b["node"].startswith("grasp") for b in backtracks)
    agent = knocked[0]["agent"]
    assert all(b["agents"] == [load_task("block_stacking").agent_index[agent]] for b in backtracks)


def test_pick_and_pour_pours_every_drop_into_the_held_container():
    result, verdict = episode("pick_and_pour", 0, max_time=40.0)
    assert result.metrics["success"], result.metrics["reason"]
    info = verdict.info
    assert info["poured"] and info["drops_in_container"] == 16 and info["drops_spilled"] == 0
    done = {e["node"]: e for e in result.events if e["type"] == "progress"}
    assert sorted(done["meet"]["agents"]) == [0, 1] and done["wait"]["t"] >= done["upright"]["t"]


def test_knock_out_finds_a_container_held_by_its_handle():
    dist = Disturbance(kind="knock_out", after_node="grasp_container", delay=0.5)
    result, _verdict = episode("pick_and_pour", 0, max_time=5.0, disturbance=dist)
    knocked = [e for e in result.events if e.get("type") == "disturbance"]
    assert knocked and knocked[0]["applied"], knocked
    assert knocked[0]["object"] == "container" and knocked[0]["agent"] == "right"


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("task", ["two_robot_stack_cube", "two_robot_stack_cube_lift_first"])
def test_two_robot_stack_cube_from_a_task_file(task, seed):
    result, verdict = episode(task, seed, id="TwoRobotStackCube-v1", max_episode_steps=800)
    assert result.metrics["success"], result.metrics["reason"]
    assert verdict.info["is_cubeA_on_cubeB"] and verdict.info["cubeB_placed"]
    assert result.metrics["tracking_faults"] == 0


@pytest.mark.parametrize("seed", range(5))
def test_stack_pyramid_from_a_task_file(seed):
    """ManiSkill's own StackPyramid-v1 (a Panda with a wrist camera), cubes 6 cm apart."""
    result, verdict = episode("stack_pyramid", seed, id="StackPyramid-v1")
    assert result.metrics["success"], result.metrics["reason"]
    assert verdict.success
    assert result.metrics["tracking_faults"] == 0


def test_an_arm_that_cannot_follow_is_a_tracking_fault():
    """The arms hold still whatever they are commanded: faults, counted, with the reason."""
    from goc_maniskill.world import ManiSkillWorld

    class Frozen(ManiSkillWorld):
        def _send(self, goal, qpos):
            super()._send(qpos + self.bias, qpos)

    env = Frozen(load_gain=0.0)  # no load compensation: nothing moves them
    try:
        result = run_episode(env, GroundTruth(), _planner(), load_task("block_stacking"), 0, 5.0)
    finally:
        env.close()
    m = result.metrics
    faults = [e for e in result.events if e["type"] == "tracking_fault"]
    assert faults and {f["agent"] for f in faults} <= {0, 1}
    assert m["tracking_faults"] == len(faults) and not m["success"]
    assert "did not follow its command" in m["reason"]
    lim = env.tracking_limits
    assert all(f["progress"] < lim.min_progress or f["error"] > lim.max_error for f in faults)


def test_multi_arm_stacking_8_cubes_3_arms():
    result, verdict = episode("multi_stacking_8x3", 0, max_time=120.0)
    assert result.metrics["success"], result.metrics["reason"]
    assert verdict.success


def test_step_limit_ends_the_episode():
    result, verdict = episode("block_stacking", 0, max_episode_steps=20)
    m = result.metrics
    assert not m["success"] and "step limit" in m["reason"]
    assert m["cycles"] == 20 and not verdict.success


def test_video_is_recorded_into_the_run_dir(tmp_path):
    import subprocess
    import sys

    import cv2

    run_dir = tmp_path / "run"
    cmd = [
        sys.executable, "-m", "goc_framework.cli", "run", "env=maniskill", "video=true",
        "max_time=0.5", f"hydra.run.dir={run_dir}",
    ]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    video = cv2.VideoCapture(str(run_dir / "video.mp4"))
    frames = 0
    while video.read()[0]:
        frames += 1
    assert frames >= 10  # 0.5 s at 20 Hz, plus the first frame

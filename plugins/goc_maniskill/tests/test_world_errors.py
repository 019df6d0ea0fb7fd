"""Bad input to the ManiSkill world fails early with messages that list the valid choices."""

from __future__ import annotations

import pytest
import yaml
from goc_maniskill.world import ManiSkillWorld

from goc_framework.errors import ConfigError
from goc_framework.model.task_file import load_task

TWO_CUBES = {
    "name": "probe",
    "agents": [
        {"name": "left", "base": [0.0, -0.75, 0.0], "reach": 0.95},
        {"name": "right", "base": [0.0, 0.75, 0.0], "reach": 0.95},
    ],
    "keypoints": {"a": {"object": "cubeA"}},
    "subtasks": ["s"],
    "nodes": [{"id": "g", "subtask": "s", "constraints": [{"type": "grasp", "keypoint": "a"}]}],
    "edges": [],
}


def _task(tmp_path, **changes):
    data = {**TWO_CUBES, **changes}
    path = tmp_path / "probe.yaml"
    path.write_text(yaml.safe_dump(data))
    return load_task(str(path))


def test_unknown_env_id_lists_registered_envs(tmp_path):
    world = ManiSkillWorld(id="NoSuchEnv-v9")
    with pytest.raises(ConfigError, match="NoSuchEnv-v9") as err:
        world.reset(_task(tmp_path), 0)
    assert "TwoRobotStackCube-v1" in str(err.value)
    assert "GocBlockStacking-v1" in str(err.value)


def test_unknown_actor_lists_the_env_actors(tmp_path):
    task = _task(tmp_path, keypoints={"a": {"object": "cubeZ"}})
    world = ManiSkillWorld(id="TwoRobotStackCube-v1")
    try:
        with pytest.raises(ConfigError, match="cubeZ") as err:
            world.reset(task, 0)
    finally:
        world.close()
    assert "cubeA" in str(err.value) and "goal_region" in str(err.value)


def test_robot_count_must_match_the_agents(tmp_path):
    agents = [*TWO_CUBES["agents"], {"name": "third", "base": [0.7, 0.0, 0.0]}]
    world = ManiSkillWorld(id="TwoRobotStackCube-v1")
    try:
        with pytest.raises(ConfigError, match="2 robot"):
            world.reset(_task(tmp_path, agents=agents), 0)
    finally:
        world.close()


def test_task_scene_needs_scene_objects(tmp_path):
    with pytest.raises(ConfigError, match="scene"):
        ManiSkillWorld().reset(_task(tmp_path), 0)


def test_bad_control_mode_lists_the_valid_ones():
    with pytest.raises(ConfigError, match="pd_joint_pos_vel"):
        ManiSkillWorld(control_mode="pd_ee_pose")


def test_unknown_disturbance_and_object(stacking_world):
    world, _ = stacking_world
    with pytest.raises(ConfigError, match="knock_out"):
        world.disturb("earthquake")
    with pytest.raises(ConfigError, match="red"):
        world.disturb("push", object="purple", velocity=[0.1, 0, 0])
    with pytest.raises(ConfigError, match="valid"):
        world.disturb("push", object="red", speed=1.0)


def test_the_world_reports_the_scene_envs_goal_slack():
    from goc_maniskill.envs import GOAL_SLACK
    from goc_maniskill.world import ManiSkillWorld

    assert ManiSkillWorld.goal_slack == GOAL_SLACK


@pytest.mark.parametrize("gain", [-0.1, 1.5])
def test_load_gain_outside_0_1_is_refused(gain):
    with pytest.raises(ConfigError, match=r"env.load_gain must be in \[0, 1\]"):
        ManiSkillWorld(load_gain=gain)


@pytest.mark.parametrize(
    "bad", [{"tracking_error": 0.0}, {"tracking_time": -1.0}, {"tracking_travel": "far"}]
)
def test_bad_tracking_limits_are_a_config_error_naming_the_keys(bad):
    from goc_maniskill.world import ManiSkillWorld

    with pytest.raises(ConfigError, match=r"env\.tracking_error, env\.tracking_time"):
        ManiSkillWorld(**bad)


def test_an_unknown_disturbance_is_refused_before_the_episode():
    from goc_maniskill.world import ManiSkillWorld

    from goc_framework.experiments.episode import Disturbance
    from goc_framework.experiments.run import check_world_disturbances

    world = ManiSkillWorld()  # built, not reset: no env yet
    check_world_disturbances(world, [Disturbance(kind="knock_out", at_time=1.0)], ["disturbance"])
    with pytest.raises(ConfigError, match=r"disturbance\.kind='nope'.*valid: knock_out"):
        check_world_disturbances(world, [Disturbance(kind="nope", at_time=1.0)], ["disturbance"])
    with pytest.raises(ConfigError, match=r"disturbance\.params.*valid: agent, displacement"):
        check_world_disturbances(
            world,
            [Disturbance(kind="knock_out", at_time=1.0, params={"speed": 1})],
            ["disturbance"],
        )

"""Our ManiSkill envs: a task file's scene, its seeded layout, its success check, disturbances."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from goc_maniskill.envs import layout

from goc_framework.interfaces.world import Command
from goc_framework.model.scene import jittered_xy, parse_objects


def _place(env, name, xyz):
    body = env.bodies[name]
    body.set_pose(type(body.pose).create_from_pq(p=torch.tensor([xyz], dtype=torch.float32)))
    body.set_linear_velocity(torch.zeros((1, 3)))


def _settle(world, steps=10):
    """Step the world with the arms holding still and the grippers open."""
    q = world._observe([a.state(x) for a, x in zip(world.arms, world._qpos(), strict=True)]).q
    hold = Command(0.05, q[None], np.zeros_like(q)[None], np.zeros(len(q), bool))
    for _ in range(steps):
        world.step(hold)


def test_layout_matches_the_kinematic_world(stacking_world):
    _, task = stacking_world
    specs = parse_objects(task.scene["objects"])
    xy = jittered_xy(specs, np.random.default_rng(3))
    placed = layout(specs, 3, yaw_jitter=0.4)
    for (centre, yaw), ref, spec in zip(placed, xy, specs, strict=True):
        assert np.allclose(centre[:2], ref)
        assert centre[2] == pytest.approx(spec.half[2])
        assert abs(yaw) <= 0.4


def test_reset_builds_the_scene_at_the_seeded_layout(stacking_world):
    world, task = stacking_world
    obs = world.reset(task, 3)
    specs = parse_objects(task.scene["objects"])
    for (centre, _), spec in zip(layout(specs, 3, 0.4), specs, strict=True):
        assert np.allclose(obs.keypoints[spec.name], centre, atol=2e-3)
    assert np.allclose(obs.keypoints["goal"], [0.0, 0.0, 0.02])


def test_success_needs_the_tower_at_the_goal(stacking_world):
    world, task = stacking_world
    world.reset(task, 0)
    env = world.env
    assert not world.evaluate().success
    _place(env, "red", [0.0, 0.0, 0.02])
    _place(env, "green", [0.0, 0.0, 0.0605])
    _place(env, "blue", [0.0, 0.0, 0.101])
    _settle(world, 30)
    verdict = world.evaluate()
    assert verdict.success, verdict.info
    _place(env, "blue", [0.03, 0.0, 0.101])  # blue 3 cm off the tower's axis
    _settle(world, 30)
    verdict = world.evaluate()
    assert not verdict.success and "goal_holds" in verdict.reason


def test_push_move_object_and_move_goal(stacking_world):
    world, task = stacking_world
    world.reset(task, 0)
    before = world.binding.positions(world.env)
    event = world.disturb("push", object="blue", velocity=[0.3, 0.0, 0.0])
    assert event["applied"] and event["object"] == "blue"
    _settle(world, 20)
    assert world.binding.positions(world.env)["blue"][0] > before["blue"][0] + 0.01
    world.disturb("move_object", object="red", delta=[0.0, 0.05, 0.0])
    assert np.allclose(
        world.binding.positions(world.env)["red"][:2],
        before["red"][:2] + np.array([0.0, 0.05]),
        atol=1e-3,
    )
    event = world.disturb("move_goal", keypoint="goal", position=[0.05, 0.02, 0.02])
    assert np.allclose(world.binding.positions(world.env)["goal"], [0.05, 0.02, 0.02])
    assert np.allclose(world.env.fixed["goal"], [0.05, 0.02, 0.02])
    assert event["kind"] == "move_goal"


def _pour_task(tmp_path, liquid):
    import yaml

    from goc_framework.model.task_file import builtin_task_dir, load_task

    data = yaml.safe_load((builtin_task_dir() / "pick_and_pour.yaml").read_text())
    data["scene"]["liquid"] = liquid
    path = tmp_path / "pour.yaml"
    path.write_text(yaml.safe_dump(data))
    return load_task(str(path))


def test_liquid_drops_start_in_the_cup(tmp_path):
    from goc_maniskill.world import ManiSkillWorld

    task = _pour_task(tmp_path, {"cup": "cup", "container": "container", "count": 6})
    world = ManiSkillWorld()
    try:
        world.reset(task, 0)
        assert world.env.liquid_state() == {"in_container": 0, "in_cup": 6, "spilled": 0}
        _settle(world, 10)
        assert world.env.liquid_state()["in_cup"] == 6
    finally:
        world.close()


def test_handle_keypoint_is_the_rotated_offset_and_a_grasp_point():
    from goc_maniskill.binding import Binding
    from goc_maniskill.world import ManiSkillWorld

    from goc_framework.model.geometry import quat_to_matrix
    from goc_framework.model.task_file import load_task

    task = load_task("pick_and_pour")
    world = ManiSkillWorld()
    try:
        obs = world.reset(task, 3)  # a yawed container: the offset turns with it
        pose = world.env.bodies["container"].pose
        rot = quat_to_matrix(pose.q[0].cpu().numpy().astype(float))
        assert abs(np.arctan2(rot[1, 0], rot[0, 0])) > 0.01
        want = pose.p[0].cpu().numpy() + rot @ np.asarray(task.keypoints["handle"].offset)
        np.testing.assert_allclose(obs.keypoints["handle"], want, atol=1e-5)
        np.testing.assert_allclose(world.env.keypoints()["handle"], want, atol=1e-5)
        poses = world.binding.poses()
        points = world.binding.grasp_points(poses)
        assert len(points["container"]) == 2 and len(points["cup"]) == 1
        free = Binding.free_bodies(poses, set(), world.kinds, points)
        assert free["container@0"][2] == "handle"
        info = world.env.evaluate()
        assert not bool(info["poured"]) and int(info["drops_in_cup"]) == 16
    finally:
        world.close()


@pytest.mark.parametrize(
    ("liquid", "fragment"),
    [
        ({"cup": "cup", "container": "container", "fraction": 1.5}, "fraction in (0, 1]"),
        ({"cup": "cup", "container": "container", "colour": "blue"}, "unknown key(s)"),
    ],
)
def test_bad_liquid_is_named(tmp_path, liquid, fragment):
    from goc_maniskill.world import ManiSkillWorld

    from goc_framework.errors import ConfigError

    task = _pour_task(tmp_path, liquid)
    with pytest.raises(ConfigError) as err:
        ManiSkillWorld().reset(task, 0)
    assert fragment in str(err.value) and "scene.liquid" in str(err.value)


def test_liquid_must_name_cups(tmp_path):
    from goc_maniskill.world import ManiSkillWorld

    from goc_framework.errors import ConfigError

    task = _pour_task(tmp_path, {"cup": "cup", "container": "table"})
    with pytest.raises(ConfigError, match="container"):
        ManiSkillWorld().reset(task, 0)


@pytest.mark.parametrize(
    ("env_id", "kwargs", "robots", "bodies"),
    [
        ("GocBlockStacking-v1", {}, 2, 3),
        ("GocPickAndPour-v1", {}, 2, 2),
        ("GocMultiArmStacking-v1", {"num_cubes": 5, "num_arms": 4}, 4, 5),
    ],
)
def test_registered_envs_work_standalone(env_id, kwargs, robots, bodies):
    import gymnasium as gym

    env = gym.make(env_id, obs_mode="none", sim_backend="cpu", render_backend="cpu", **kwargs)
    try:
        env.reset(seed=1)
        u = env.unwrapped
        assert len(u.arm_agents) == robots and len(u.bodies) == bodies
        info = u.evaluate()
        assert not bool(info["success"]) and bool(info["released"])
    finally:
        env.close()


def test_rgbd_centroids_in_the_block_stacking_scene():
    from goc_maniskill.world import ManiSkillWorld

    from goc_framework.model.task_file import load_task
    from goc_framework.perception.rgbd import RgbdPerception, backproject

    task = load_task("block_stacking")
    world = ManiSkillWorld(cameras=True)
    try:
        obs = world.reset(task, 0)
        src = RgbdPerception()
        src.reset(task)
        out = src.observe(obs)
        cam = obs.frames["cameras"]["base_camera"]
        for k in ("red", "green", "blue"):
            err = np.linalg.norm(out.keypoints[k] - obs.keypoints[k])
            assert err < 4e-3, (k, err)  # top face + known size: a few mm
            mask = cam["segmentation"] == obs.frames["objects"][k]["id"]
            plain = backproject(cam["depth"], cam["intrinsic"], cam["extrinsic"], mask).mean(0)
            assert np.linalg.norm(plain - obs.keypoints[k]) > 8e-3  # the plain mean is not
        assert src.summary()["keypoint_error_max_m"] < 4e-3
    finally:
        world.close()

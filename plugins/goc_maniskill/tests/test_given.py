"""Bound objects hidden from the env's cameras come in the frames as given positions."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from goc_maniskill.frames import given_positions

from goc_framework import load_task, registry


def _actor(name: str, p: list[float]) -> SimpleNamespace:
    return SimpleNamespace(name=name, pose=SimpleNamespace(p=np.array([p])))


def test_only_hidden_bound_objects_are_given() -> None:
    goal, cube = _actor("goal_site", [0.1, 0.2, 0.3]), _actor("cube", [0.0, 0.0, 0.02])
    env = SimpleNamespace(_hidden_objects=[goal, _actor("unbound", [1, 1, 1])])
    given = given_positions(env, {"goal_site": goal, "cube": cube})
    assert set(given) == {"goal_site"}
    np.testing.assert_allclose(given["goal_site"], [0.1, 0.2, 0.3])
    assert given["goal_site"].shape == (3,)
    assert given_positions(SimpleNamespace(), {"cube": cube}) == {}


@pytest.mark.slow
def test_pick_cube_frames_give_the_goal_site_at_the_envs_goal() -> None:
    world = registry.create("env", "maniskill", id="PickCube-v1", cameras=True)
    try:
        obs = world.reset(load_task("pick_cube"), 0)
        env = world.env
        goal = np.asarray(env.goal_site.pose.p[0].cpu(), float)
        state = env.get_obs(info=env.get_info())
        stated = np.asarray(state["extra"]["goal_pos"][0].cpu(), float)
    finally:
        world.close()
    given = obs.frames["given"]
    assert set(given) == {"goal_site"}
    np.testing.assert_allclose(given["goal_site"], goal, atol=1e-6)
    np.testing.assert_allclose(given["goal_site"], stated, atol=1e-6)
    assert "cube" not in given  # the cameras see it

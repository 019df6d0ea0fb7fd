"""Panda kinematics against finite differences of SAPIEN's own forward kinematics."""

from __future__ import annotations

import numpy as np
import pytest
from goc_maniskill.kinematics import ARM_DOF, PandaArm

STEP = 1e-4


@pytest.fixture(scope="module")
def arm(stacking_world):
    world, _ = stacking_world
    return world.arms[0], world._qpos()[0]


def _fd(arm: PandaArm, q: np.ndarray, what) -> np.ndarray:
    cols = []
    for k in range(ARM_DOF):
        dq = np.zeros(ARM_DOF)
        dq[k] = STEP
        cols.append((what(arm.state(q + dq)) - what(arm.state(q - dq))) / (2 * STEP))
    return np.stack(cols, axis=-1)


def test_tcp_jacobian_matches_finite_differences(arm):
    panda, q = arm
    s = panda.state(q)
    fd = _fd(panda, q, lambda st: st.tcp)
    assert np.allclose(s.jac[:3], fd, atol=2e-4)


def test_angular_jacobian_matches_rotation_differences(arm):
    panda, q = arm
    s = panda.state(q)
    for k in range(ARM_DOF):
        dq = np.zeros(ARM_DOF)
        dq[k] = STEP
        w = (panda.state(q + dq).rot @ s.rot.T - panda.state(q - dq).rot @ s.rot.T) / (2 * STEP)
        omega = np.array([w[2, 1], w[0, 2], w[1, 0]])
        assert np.allclose(s.jac[3:, k], omega, atol=2e-4)


def test_sphere_jacobians_match_finite_differences(arm):
    panda, q = arm
    s = panda.state(q)
    fd = _fd(panda, q, lambda st: st.spheres)
    assert np.allclose(s.sphere_jac, fd, atol=2e-4)


def test_world_frame_tcp_matches_the_simulator(stacking_world):
    world, _ = stacking_world
    for agent, arm, q in zip(world.env.arm_agents, world.arms, world._qpos(), strict=True):
        sim = np.asarray(agent.tcp.pose.p[0], float)
        assert np.allclose(arm.state(q).tcp, sim, atol=1e-4)


def test_home_pose_points_down_in_front_of_the_base(stacking_world):
    world, task = stacking_world
    for arm, q, agent in zip(world.arms, world._qpos(), task.agents, strict=True):
        s = arm.state(q)
        base = np.asarray(agent.base, float)
        toward = -base[:2] / np.linalg.norm(base[:2])
        assert np.isclose((s.tcp[:2] - base[:2]) @ toward, 0.3, atol=0.01)
        assert np.isclose(s.tcp[2], 0.2, atol=0.01)
        assert s.rot[2, 2] < -0.99  # TCP z axis points down


def test_body_sphere_jacobians_match_finite_differences(arm):
    panda, q = arm
    s = panda.state(q)
    fd = _fd(panda, q, lambda st: st.body_spheres)
    assert s.body_spheres.shape == (len(panda.body_spheres), 3)
    assert np.allclose(s.body_sphere_jac, fd, atol=2e-4)


def test_the_palm_cover_stays_above_the_fingers(arm):
    """The cover kept from bodies ends above the TCP (a gripper may reach between cubes)."""
    panda, q = arm
    s = panda.state(q)
    hand = [i for i, sp in enumerate(panda.body_spheres) if sp.link == "panda_hand"]
    down = -s.rot[:, 2]  # the TCP z axis points down: up is -z
    lowest = min(float((s.body_spheres[i] - s.tcp) @ down) - panda.body_radii[i] for i in hand)
    assert lowest > 0.03
    # the main cover's hand sphere reaches much lower (it is kept from the table and arms)
    main = [i for i, sp in enumerate(panda.spheres) if sp.link == "panda_hand"]
    assert min(float((s.spheres[i] - s.tcp) @ down) - panda.radii[i] for i in main) < 0.01

"""The joint-space step: a pure builder checked on hand-made arm states, solved with piqp."""

from __future__ import annotations

import numpy as np
import pytest
from goc_maniskill.joint_step import (
    JointStepOptions,
    JointStepSolver,
    build_joint_step,
    num_rows,
    rotation_log,
)
from goc_maniskill.kinematics import ArmState
from scipy.spatial.transform import Rotation

DT = 0.05


@pytest.fixture
def rng() -> np.random.Generator:
    """The test's own seeded generator: what one test draws does not depend on the others."""
    return np.random.default_rng(0)


def _arm(
    tcp, spheres, jac=None, sphere_jac=None, qpos=None, rng: np.random.Generator | None = None
) -> ArmState:
    """An arm state; Jacobians not given are drawn from ``rng`` (then required)."""
    spheres = np.atleast_2d(np.asarray(spheres, float))
    if (jac is None or sphere_jac is None) and rng is None:
        raise ValueError("random Jacobians need the test's generator (the rng fixture)")
    jac = rng.normal(size=(6, 7)) if jac is None else jac
    sj = rng.normal(size=(len(spheres), 3, 7)) * 0.3 if sphere_jac is None else sphere_jac
    return ArmState(
        np.zeros(7) if qpos is None else qpos, np.asarray(tcp, float), np.eye(3), jac, spheres, sj
    )


LIMITS = (np.full(7, -2.0), np.full(7, 2.0))
REST = np.zeros((2, 7))


def _solve(arms, targets, opts=JointStepOptions(), radii=None, rots=None):  # noqa: B008
    radii = np.full(arms[0].spheres.shape[0], 0.05) if radii is None else radii
    rots = np.stack([a.rot for a in arms]) if rots is None else rots
    qp = build_joint_step(
        arms, radii, np.asarray(targets, float), rots, LIMITS, REST[: len(arms)], DT, opts
    )
    return qp, JointStepSolver().solve(qp)


@pytest.mark.parametrize("seed", range(5))
def test_rotation_log_matches_scipy(seed):
    r = Rotation.random(random_state=seed)
    assert np.allclose(rotation_log(r.as_matrix()), r.as_rotvec(), atol=1e-8)


def test_rotation_log_near_pi():
    r = Rotation.from_rotvec([0.0, np.pi - 1e-6, 0.0])
    assert np.allclose(np.abs(rotation_log(r.as_matrix())), np.abs(r.as_rotvec()), atol=1e-4)


def test_free_step_tracks_the_target_to_first_order(rng):
    arm = _arm([0.3, 0.0, 0.3], [[0.3, 0.0, 0.6]], rng=rng)
    _, dq = _solve([arm], [[0.31, 0.005, 0.295]])
    assert np.allclose(arm.jac[:3] @ dq, [0.01, 0.005, -0.005], atol=5e-4)


def test_joint_speed_and_position_limits_hold(rng):
    qpos = np.array([1.99, 0, 0, 0, 0, 0, 0])
    arm = _arm([0.3, 0.0, 0.3], [[0.3, 0.0, 0.6]], qpos=qpos, rng=rng)
    opts = JointStepOptions(qd_max=1.0)
    _, dq = _solve([arm], [[0.5, 0.2, 0.1]], opts)
    assert np.all(np.abs(dq) <= 1.0 * DT + 1e-7)
    # joint 0 starts inside the margin band [1.98, 2.0]: it may stay or back off, never go on
    # (not "back to 1.98": that holds only for some random Jacobians)
    assert dq[0] <= 1e-7


def test_table_rows_keep_spheres_and_tcp_up():
    jac = np.zeros((6, 7))
    jac[2, 0] = 1.0  # joint 0 moves the TCP straight down/up
    sj = np.zeros((1, 3, 7))
    sj[0, 2, 0] = 1.0
    arm = _arm([0.3, 0.0, 0.02], [[0.3, 0.0, 0.07]], jac=jac, sphere_jac=sj)
    opts = JointStepOptions(table_clearance=0.01, tcp_clearance=0.008)
    _, dq = _solve([arm], [[0.3, 0.0, -0.5]], opts, radii=np.array([0.05]))
    # the sphere (z 0.07, r 0.05) may go down only to 0.06: dz >= -0.01
    assert dq[0] == pytest.approx(-0.01, abs=1e-5)


def test_arm_arm_rows_keep_spheres_apart():
    ja, jb = np.zeros((6, 7)), np.zeros((6, 7))
    ja[0, 0], jb[0, 0] = 1.0, 1.0  # joint 0 of each arm moves its TCP along x
    sa, sb = np.zeros((1, 3, 7)), np.zeros((1, 3, 7))
    sa[0, 0, 0], sb[0, 0, 0] = 1.0, 1.0
    a = _arm([0.0, 0.0, 0.5], [[0.0, 0.0, 0.5]], jac=ja, sphere_jac=sa)
    b = _arm([0.14, 0.0, 0.5], [[0.14, 0.0, 0.5]], jac=jb, sphere_jac=sb)
    opts = JointStepOptions(arm_clearance=0.02, push_speed=1.0)
    # they aim 6 cm apart: the spheres (r 0.05 each) must stay 0.12 apart
    _, dq = _solve([a, b], [[0.04, 0, 0.5], [0.10, 0, 0.5]], opts, radii=np.array([0.05]))
    gap = (0.14 + dq[7]) - (0.0 + dq[0])
    assert gap == pytest.approx(0.12, abs=1e-4)
    assert dq[0] > 0 and dq[7] < 0  # both still move toward their targets


def test_too_close_pairs_separate_at_the_push_speed():
    ja, jb = np.zeros((6, 7)), np.zeros((6, 7))
    sa, sb = np.zeros((1, 3, 7)), np.zeros((1, 3, 7))
    sa[0, 0, 0], sb[0, 0, 0] = 1.0, 1.0
    a = _arm([0.0, 0.0, 0.5], [[0.0, 0.0, 0.5]], jac=ja, sphere_jac=sa)
    b = _arm([0.05, 0.0, 0.5], [[0.05, 0.0, 0.5]], jac=jb, sphere_jac=sb)
    opts = JointStepOptions(push_speed=0.2)
    _, dq = _solve([a, b], [[0.0, 0, 0.5], [0.05, 0, 0.5]], opts, radii=np.array([0.05]))
    assert (dq[7] - dq[0]) == pytest.approx(0.2 * DT, abs=5e-4)


def test_shape_is_fixed_whatever_the_geometry(rng):
    a = _arm([0, 0, 0.5], [[0, 0, 0.5], [0, 0, 0.6]], rng=rng)
    far = _arm([2, 0, 0.5], [[2, 0, 0.5], [2, 0, 0.6]], rng=rng)
    near = _arm([0.05, 0, 0.5], [[0.05, 0, 0.5], [0.05, 0, 0.6]], rng=rng)
    opts = JointStepOptions()
    qp_far, _ = _solve([a, far], [[0, 0, 0.5], [2, 0, 0.5]], opts, radii=np.array([0.05, 0.05]))
    qp_near, _ = _solve(
        [a, near], [[0, 0, 0.5], [0.05, 0, 0.5]], opts, radii=np.array([0.05, 0.05])
    )
    assert qp_far.G.shape == qp_near.G.shape == (num_rows(2, 2, opts), 14)
    assert np.count_nonzero(qp_far.G[-opts.pairs_per_arm_pair :]) == 0
    assert np.count_nonzero(qp_near.G[-opts.pairs_per_arm_pair :]) > 0


def test_a_large_turn_is_tracked_at_most_max_rot_step_and_keeps_the_tcp(rng):
    """A wrist turning half a radian to a new grasp yaw does not pull the TCP off its target."""
    arm = _arm([0.3, 0.0, 0.3], [[0.3, 0.0, 0.6]], rng=rng)
    turned = Rotation.from_rotvec([0.0, 0.0, 0.55]).as_matrix()[None]
    opts = JointStepOptions(qd_max=100.0)  # no joint bound active: the weights decide
    _, dq = _solve([arm], [arm.tcp], opts, rots=turned)
    turn = arm.jac[3:] @ dq
    # it turns towards the target by the truncated error, not the whole 0.55 rad ...
    assert np.linalg.norm(turn) <= opts.max_rot_step + 1e-6
    assert turn[2] > 0.5 * opts.max_rot_step
    # ... and the TCP stays where it is
    assert np.linalg.norm(arm.jac[:3] @ dq) < 2e-3
    untruncated = JointStepOptions(qd_max=100.0, max_rot_step=10.0)
    _, dq_full = _solve([arm], [arm.tcp], untruncated, rots=turned)
    assert np.linalg.norm(arm.jac[3:] @ dq_full) > 2 * opts.max_rot_step

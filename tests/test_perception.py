"""Perception sources: the degraded wrapper, keypoint memory ages, stale keypoints in the cycle."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from goc_test_helpers import observe

from goc_framework import load_task
from goc_framework.errors import ConfigError
from goc_framework.perception.sources import Degraded
from goc_framework.planning.observed import KeypointMemory

TASK = load_task("block_stacking")
KPS = {
    "red": [0.1, -0.25, 0.02],
    "green": [0.1, 0.25, 0.02],
    "blue": [-0.25, 0.0, 0.02],
    "goal": [0.0, 0.0, 0.02],
}
Q = [[0.0, -0.3, 0.2, 0.0], [0.0, 0.3, 0.2, 0.0]]


def frames(n, dt=0.05):
    """``n`` observations in which red moves +1 cm in x per frame."""
    for i in range(n):
        kps = {**KPS, "red": [0.1 + 0.01 * i, -0.25, 0.02]}
        yield observe(Q, kps, t=i * dt)


def test_noise_has_the_configured_spread():
    src = Degraded(noise=0.003, seed=1)
    src.reset(TASK)
    errs = [src.observe(o).keypoints["red"] - np.asarray(o.keypoints["red"]) for o in frames(400)]
    assert np.std(np.asarray(errs)) == pytest.approx(0.003, rel=0.1)


def test_fixed_keypoints_are_exact_and_never_dropped():
    src = Degraded(noise=0.01, dropout=1.0)
    src.reset(TASK)
    for i, o in enumerate(frames(5)):
        out = src.observe(o)
        assert set(out.keypoints) == ({"red", "green", "blue", "goal"} if i == 0 else {"goal"})
        np.testing.assert_array_equal(out.keypoints["goal"], KPS["goal"])


def test_latency_delivers_old_frames_with_their_age():
    src = Degraded(latency=0.1)
    src.reset(TASK)
    outs = [src.observe(o) for o in frames(6)]
    assert outs[0].keypoint_age["red"] == 0.0  # the first frame at once
    assert outs[5].keypoints["red"][0] == pytest.approx(0.1 + 0.01 * 3)  # 0.1 s = 2 frames old
    assert outs[5].keypoint_age["red"] == pytest.approx(0.1)


def test_dropout_rate():
    src = Degraded(dropout=0.3, seed=2)
    src.reset(TASK)
    seen = sum("red" in src.observe(o).keypoints for o in frames(500))
    assert seen / 500 == pytest.approx(0.7, abs=0.06)


def test_the_first_frame_is_whole_whatever_the_dropout():
    for seed in range(20):  # the planner cannot start without every keypoint
        src = Degraded(dropout=0.9, seed=seed)
        src.reset(TASK)
        first = src.observe(next(frames(1)))
        assert {"red", "green", "blue", "goal"} <= set(first.keypoints)


@pytest.mark.parametrize("bad", [{"noise": -1.0}, {"dropout": 1.5}, {"latency": -0.1}])
def test_bad_settings_are_config_errors(bad):
    with pytest.raises(ConfigError, match=next(iter(bad))):
        Degraded(**bad)


def test_memory_holds_lost_keypoints_and_ages_them():
    memory = KeypointMemory(TASK)
    first = memory.complete(observe(Q, KPS, t=0.0))
    assert first.keypoint_age["red"] == 0.0
    lost = {k: v for k, v in KPS.items() if k != "red"}
    later = memory.complete(observe(Q, lost, t=0.3))
    np.testing.assert_array_equal(later.keypoints["red"], KPS["red"])
    assert later.keypoint_age["red"] == pytest.approx(0.3)
    assert later.keypoint_age["green"] == 0.0 and later.keypoint_age["goal"] == 0.0


@pytest.mark.parametrize(("max_age", "waits"), [(0.2, True), (float("inf"), False)])
def test_stale_keypoints_do_not_progress(solvers, max_age, waits):
    from goc_framework.mpc.cycle import GocMpc
    from goc_framework.mpc.options import CycleOptions

    mpc = GocMpc(TASK, *solvers, options=CycleOptions(max_keypoint_age=max_age))
    start = observe(Q, KPS, t=0.0)
    mpc.reset(start)
    mpc.step(start)
    w = mpc.cand.problem.waypoint(mpc.cand.solution.w, 0, "grasp_red")
    at_red = [list(w), Q[1]]
    lost = {k: v for k, v in KPS.items() if k != "red"}
    mpc.step(observe(at_red, lost, t=0.5))  # red last seen 0.5 s ago: unknown with 0.2 s
    assert ("grasp_red" in mpc.remaining) == waits
    mpc.step(observe(at_red, KPS, t=0.55))  # seen again: the grasp progresses
    assert "grasp_red" not in mpc.remaining


def test_frame_dropout_loses_whole_frames_but_never_the_first():
    src = Degraded(frame_dropout=0.2, seed=3)
    src.reset(TASK)
    outs = [src.observe(o) for o in frames(500)]
    assert {"red", "green", "blue"} <= set(outs[0].keypoints)
    lost = [not ({"red", "green", "blue"} & set(o.keypoints)) for o in outs]
    assert sum(lost) / 500 == pytest.approx(0.2, abs=0.05)
    assert src.summary() == {"frames": 500, "frames_lost": sum(lost)}
    assert all("goal" in o.keypoints for o in outs)  # fixed points are always known


def test_degraded_wraps_another_source_and_refuses_itself():
    src = Degraded(source="ground_truth")
    assert src.inner.name == "ground_truth"
    assert src.summary() == {"frames": 0, "frames_lost": 0}
    with pytest.raises(ConfigError, match="itself"):
        Degraded(source="degraded")


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@pytest.mark.parametrize("tilt", [0.0, 0.7, 2.1])
def test_an_unseen_held_keypoint_turns_with_its_gripper(tilt):
    # red held by agent 0, 1 cm below its tool point: seen upright, then tilted out of view
    memory = KeypointMemory(TASK)
    q = np.array(Q, float)
    q[0, :3] = KPS["red"] + np.array([0.0, 0.0, 0.01])
    seen = dataclasses.replace(observe(q, KPS, t=0.0), tool_rotations=np.stack([np.eye(3)] * 2))
    memory.carry(memory.complete(seen), {"red": 0}, {"red": np.array([0.0, 0.0, -0.01])})
    # the gripper moves 5 cm in x and turns about its y axis; red is not seen
    q2 = q.copy()
    q2[0, 0] += 0.05
    rots = np.stack([rot_y(tilt), np.eye(3)])
    lost = {k: v for k, v in KPS.items() if k != "red"}
    unseen = dataclasses.replace(observe(q2, lost, t=0.1), tool_rotations=rots)
    out = memory.carry(memory.complete(unseen), {"red": 0}, {"red": np.array([0.0, 0.0, -0.01])})
    expected = q2[0, :3] + rot_y(tilt) @ np.array([0.0, 0.0, -0.01])
    np.testing.assert_allclose(out.keypoints["red"], expected, atol=1e-12)
    # a world without tool rotations: the grasp offset, whatever the tilt
    memory = KeypointMemory(TASK)
    memory.carry(memory.complete(observe(q, KPS, t=0.0)), {"red": 0}, {"red": np.zeros(3)})
    out = memory.carry(memory.complete(observe(q2, lost, t=0.1)), {"red": 0}, {"red": np.zeros(3)})
    np.testing.assert_allclose(out.keypoints["red"], q2[0, :3], atol=1e-12)


def test_a_released_keypoint_forgets_its_tool_offset():
    memory = KeypointMemory(TASK)
    rots = np.stack([np.eye(3)] * 2)
    seen = dataclasses.replace(observe(Q, KPS, t=0.0), tool_rotations=rots)
    memory.carry(memory.complete(seen), {"red": 0}, {"red": np.zeros(3)})
    assert "red" in memory.in_tool
    memory.carry(memory.complete(seen), {}, {})
    assert "red" not in memory.in_tool


def test_a_keypoint_first_held_unseen_turns_from_its_grasp_offset():
    # the hand hides the cube from the first held cycle on: the grasp offset is the start
    memory = KeypointMemory(TASK)
    memory.complete(observe(Q, KPS, t=0.0))
    lost = {k: v for k, v in KPS.items() if k != "red"}
    r = np.array([0.0, 0.0, -0.01])
    first = dataclasses.replace(observe(Q, lost, t=0.1), tool_rotations=np.stack([np.eye(3)] * 2))
    memory.carry(memory.complete(first), {"red": 0}, {"red": r})
    rots = np.stack([rot_y(1.5), np.eye(3)])
    later = dataclasses.replace(observe(Q, lost, t=0.2), tool_rotations=rots)
    out = memory.carry(memory.complete(later), {"red": 0}, {"red": r})
    np.testing.assert_allclose(out.keypoints["red"], np.array(Q[0][:3]) + rot_y(1.5) @ r)

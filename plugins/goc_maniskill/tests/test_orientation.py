"""The grasp-orientation policy: rotations, their inverse, yaw choice, mode switching."""

from __future__ import annotations

import numpy as np
import pytest
from goc_maniskill.binding import HANDLE
from goc_maniskill.orientation import (
    DOWN,
    QUARTER,
    GraspOrientation,
    down_yaw,
    nearest_yaw,
    nominal,
    tilt_of,
    tilted,
)


@pytest.mark.parametrize("mode", ["down", "side"])
@pytest.mark.parametrize(("angle", "theta"), [(0.3, 0.2), (-2.0, 1.2), (3.0, -1.9)])
def test_tilt_is_recovered_from_the_rotation(mode, angle, theta):
    rot = tilted(mode, angle, theta)
    assert np.allclose(rot.T @ rot, np.eye(3))
    assert np.linalg.det(rot) == pytest.approx(1.0)
    assert tilt_of(mode, angle, rot) == pytest.approx(theta)


def test_down_points_down_and_side_points_horizontally():
    assert np.allclose(nominal("down", 0.7)[:, 2], [0, 0, -1])
    approach = nominal("side", 0.7)[:, 2]
    assert np.allclose(approach, [np.cos(0.7), np.sin(0.7), 0.0])
    fingers = tilted("side", 0.7, 1.0)[:, 2]
    assert np.allclose(fingers, approach)  # the wrist roll keeps the approach axis


def test_down_yaw_inverts_the_yaw():
    for yaw in (-3.0, -0.4, 0.0, 1.3, 3.1):
        rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        assert down_yaw(rz @ DOWN) == pytest.approx(yaw)


@pytest.mark.parametrize("neutral", [-3.0, -1.0, 0.0, 1.6, 3.1])
@pytest.mark.parametrize("body", [-2.5, -0.3, 0.4, 2.9])
def test_nearest_yaw_is_a_symmetry_of_the_box_near_home(neutral, body):
    yaw = nearest_yaw(body, neutral)
    assert abs(yaw - neutral) <= np.pi / 4 + 1e-9
    k = (yaw - body) / (np.pi / 2)
    assert k == pytest.approx(round(k), abs=1e-9)


def test_open_grippers_take_the_grasp_of_the_body_near_their_target():
    home = np.stack([nominal("down", 0.0), nominal("down", np.pi)])
    bases = np.array([[-0.6, 0.0], [0.6, 0.0]])
    policy = GraspOrientation(home, bases, radius=0.06, side_kinds=("cup",))
    bodies = {
        "cube": (np.array([0.0, 0.1]), 0.3, "cube"),
        "cup": (np.array([0.0, -0.2]), 0.0, "cup"),
    }
    targets = np.array([[0.01, 0.1, 0.1], [0.0, -0.19, 0.1]])
    policy.update(targets, np.array([False, False]), bodies)
    assert policy.mode == ["down", "side"]
    assert policy.angle[0] == pytest.approx(0.3)
    # closed grippers keep their grasp whatever they pass
    policy.update(targets[::-1], np.array([True, True]), bodies)
    assert policy.mode == ["down", "side"]


def test_cups_are_gripped_from_above_by_default():
    home = np.stack([nominal("down", 0.0)])
    policy = GraspOrientation(home, np.array([[-0.6, 0.0]]), radius=0.06)
    policy.update(
        np.array([[0.0, 0.0, 0.1]]), np.array([False]), {"cup": (np.zeros(2), 0.2, "cup")}
    )
    assert policy.mode == ["down"]


@pytest.mark.parametrize("direction", [0.3, 1.9, -2.5])
def test_handles_are_gripped_with_the_fingers_across_them(direction):
    home = np.stack([nominal("down", 0.0)])
    policy = GraspOrientation(home, np.array([[-0.6, 0.0]]), radius=0.06)
    handle = {"cup@0": (np.zeros(2), direction, HANDLE)}
    policy.update(np.array([[0.0, 0.0, 0.1]]), np.array([False]), handle)
    fingers = policy.rotation(0, 0.0)[:, 1]  # the TCP y axis: the line through the fingers
    along = np.array([np.cos(direction), np.sin(direction), 0.0])
    assert policy.mode == ["down"] and abs(fingers @ along) < 1e-9
    assert abs(policy.angle[0]) <= np.pi / 2 + 1e-9  # the one of the two nearest home


def test_cups_are_gripped_a_quarter_turn_from_home():
    home = np.stack([nominal("down", 0.0)])
    policy = GraspOrientation(home, np.array([[-0.6, 0.0]]), radius=0.06)
    policy.update(
        np.array([[0.0, 0.0, 0.1]]), np.array([False]), {"cup": (np.zeros(2), 0.2, "cup")}
    )
    assert policy.angle[0] == pytest.approx(0.2 + QUARTER)  # a symmetry of the cup ...
    policy = GraspOrientation(home, np.array([[-0.6, 0.0]]), radius=0.06, turned_kinds=())
    policy.update(
        np.array([[0.0, 0.0, 0.1]]), np.array([False]), {"cup": (np.zeros(2), 0.2, "cup")}
    )
    assert policy.angle[0] == pytest.approx(0.2)  # ... not the one nearest home


def test_a_gripper_keeps_its_grasp_while_it_rises_from_what_it_released():
    home = np.stack([nominal("down", 0.0)])
    policy = GraspOrientation(home, np.array([[-0.6, 0.0]]), radius=0.06)
    released = {"cube": (np.array([0.0, 0.0]), 0.5, "cube")}  # turned in the hand
    policy.opened(0, np.array([0.0, 0.0, 0.03]))
    open_ = np.array([False])
    policy.update(np.array([[0.0, 0.0, 0.05]]), open_, released, np.array([[0.0, 0.0, 0.04]]))
    assert policy.angle[0] == pytest.approx(0.0)  # low over it: the wrist does not turn
    policy.update(np.array([[0.0, 0.0, 0.1]]), open_, released, np.array([[0.0, 0.0, 0.09]]))
    assert policy.angle[0] == pytest.approx(0.5)  # clear of it: the cube's grasp again

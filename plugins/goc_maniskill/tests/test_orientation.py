"""The grasp-orientation policy: rotations, their inverse, yaw choice, mode switching."""

from __future__ import annotations

import numpy as np
import pytest
from goc_maniskill.binding import HANDLE
from goc_maniskill.orientation import (
    DOWN,
    QUARTER,
    SWITCH_MARGIN,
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


def _finger_line(policy: GraspOrientation) -> np.ndarray:
    """The TCP y axis (the line through the fingers) of agent 0, horizontal part."""
    return policy.rotation(0, 0.0)[:2, 1]


def test_a_target_between_two_boxes_keeps_the_box_it_is_aligned_to():
    home = np.stack([nominal("down", 0.0)])
    policy = GraspOrientation(home, np.array([[-0.6, 0.0]]), radius=0.06)
    bodies = {
        "a": (np.array([0.0, 0.0]), 0.3, "cube"),
        "b": (np.array([0.06, 0.0]), -0.4, "cube"),  # along x: clear of either's fingers
    }
    closed = np.array([False])
    policy.update(np.array([[0.02, 0.0, 0.1]]), closed, bodies)
    assert policy.aligned == ["a"] and policy.angle[0] == pytest.approx(0.3)
    # past the midpoint, but b is not nearer by the margin: still a's grasp
    policy.update(np.array([[0.03 + 0.4 * SWITCH_MARGIN, 0.0, 0.1]]), closed, bodies)
    assert policy.aligned == ["a"] and policy.angle[0] == pytest.approx(0.3)
    # clearly nearer b: b's grasp
    policy.update(np.array([[0.03 + SWITCH_MARGIN, 0.0, 0.1]]), closed, bodies)
    assert policy.aligned == ["b"] and policy.angle[0] == pytest.approx(-0.4)


@pytest.mark.parametrize("neighbour_yaw", [0.0, 0.7])
def test_open_fingers_are_turned_away_from_a_neighbouring_box(neighbour_yaw):
    home = np.stack([nominal("down", 0.0)])
    policy = GraspOrientation(home, np.array([[-0.6, 0.0]]), radius=0.06)
    # at yaw 0 the fingers lie along y; a neighbour 6 cm along y is where one would land
    bodies = {
        "a": (np.array([0.0, 0.0]), 0.0, "cube"),
        "b": (np.array([0.0, 0.06]), neighbour_yaw, "cube"),
    }
    policy.update(np.array([[0.0, 0.0, 0.1]]), np.array([False]), bodies)
    line = _finger_line(policy)
    assert abs(line[1]) < 1e-9 and abs(line[0]) == pytest.approx(1.0)  # along x: clear
    k = policy.angle[0] / QUARTER
    assert k == pytest.approx(round(k))  # still a symmetry of box a
    # with the neighbour far away, the grasp nearest home
    far = {"a": bodies["a"], "b": (np.array([0.0, 0.3]), neighbour_yaw, "cube")}
    policy = GraspOrientation(home, np.array([[-0.6, 0.0]]), radius=0.06)
    policy.update(np.array([[0.0, 0.0, 0.1]]), np.array([False]), far)
    assert policy.angle[0] == pytest.approx(0.0)


def test_a_held_box_is_turned_a_quarter_when_its_fingers_would_hit_the_neighbour():
    home = np.stack([nominal("down", 0.0)])
    policy = GraspOrientation(home, np.array([[-0.6, 0.0]]), radius=0.06)
    box = {"a": (np.array([0.3, 0.0]), 0.0, "cube")}
    policy.update(np.array([[0.3, 0.0, 0.1]]), np.array([False]), box)  # grasped at yaw 0
    assert policy.angle[0] == pytest.approx(0.0)
    closed = np.array([True])
    neighbour = {"b": (np.array([0.0, 0.0]), 0.0, "cube")}
    # placing it 5.6 cm from b along y: fingers along y would land on b
    policy.update(np.array([[0.0, 0.056, 0.1]]), closed, neighbour)
    assert abs(_finger_line(policy)[1]) < 1e-9
    assert abs(abs(policy.angle[0]) - QUARTER) < 1e-9
    # placing it on top of b (b is under the target): no turn
    policy = GraspOrientation(home, np.array([[-0.6, 0.0]]), radius=0.06)
    policy.update(np.array([[0.3, 0.0, 0.1]]), np.array([False]), box)
    policy.update(np.array([[0.0, 0.0, 0.14]]), closed, neighbour)
    assert policy.angle[0] == pytest.approx(0.0)
    # a held cup (not a box) is never turned
    policy = GraspOrientation(home, np.array([[-0.6, 0.0]]), radius=0.06)
    policy.update(
        np.array([[0.3, 0.0, 0.1]]), np.array([False]), {"cup": (np.array([0.3, 0.0]), 0.0, "cup")}
    )
    before = policy.angle[0]
    policy.update(np.array([[0.0, 0.056, 0.1]]), closed, neighbour)
    assert policy.angle[0] == pytest.approx(before)


def test_a_held_box_is_not_turned_on_its_way_past_a_neighbour():
    home = np.stack([nominal("down", 0.0)])
    policy = GraspOrientation(home, np.array([[-0.6, 0.0]]), radius=0.06)
    box = {"a": (np.array([0.3, 0.0]), 0.0, "cube")}
    policy.update(np.array([[0.3, 0.0, 0.1]]), np.array([False]), box)
    neighbour = {"b": (np.array([0.0, 0.0]), 0.0, "cube")}
    target = np.array([[0.0, 0.056, 0.1]])
    moving = np.array([[0.0, 0.09, 0.1]])  # 3.4 cm short of the target: still on its way
    policy.update(target, np.array([True]), neighbour, moving)
    assert policy.angle[0] == pytest.approx(0.0)
    policy.update(target, np.array([True]), neighbour, target.copy())  # arrived above it
    assert abs(abs(policy.angle[0]) - QUARTER) < 1e-9


def test_a_goal_marker_flat_on_the_table_turns_no_held_box():
    """TwoRobotStackCube-v1 seed 4: a cube put 4 cm from the target's centre (a `distance`
    placement) saw the kinematic target as a neighbour and was turned a quarter turn at the
    edge of the arm's reach. The world orients grippers by the bodies that move only."""
    from types import SimpleNamespace

    from goc_maniskill.world import ManiSkillWorld

    free = {
        "goal_region": (np.array([-0.023, -0.061]), 0.0, "cube"),  # 4 cm along the fingers
        "cubeA": (np.array([0.3, 0.2]), -1.79, "cube"),
        "cubeA@0": (np.array([0.3, 0.25]), 0.0, HANDLE),
    }
    world = SimpleNamespace(binding=SimpleNamespace(dynamic=frozenset({"cubeA", "cubeB"})))
    kept = ManiSkillWorld._candidates(world, free)
    assert set(kept) == {"cubeA", "cubeA@0"}
    target = np.array([[0.016, -0.07, 0.11]])
    closed = np.array([True])
    for bodies, turned in (({"goal_region": free["goal_region"]}, True), (kept, False)):
        home = np.stack([nominal("down", -QUARTER)])  # the right arm, facing -y
        policy = GraspOrientation(home, np.array([[0.0, 0.75]]), 0.06)
        policy.update(np.array([[0.3, 0.2, 0.1]]), np.array([False]), {"cubeB": free["cubeA"]})
        before = policy.angle[0]
        assert before == pytest.approx(-1.79)
        policy.update(target, closed, bodies, target.copy())
        assert bool(abs(policy.angle[0] - before) > 1.0) is turned  # the marker alone turns it

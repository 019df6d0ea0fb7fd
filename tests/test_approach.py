"""Approach, retreat and lift points around gripper nodes."""

from __future__ import annotations

import numpy as np

from goc_framework.planning.agent_rows import with_approach
from goc_framework.planning.approach import ABOVE, LIFT

H = 0.06
GRASP = np.array([0.3, 0.0, 0.02, 0.0])
PLACE = np.array([0.0, 0.2, 0.06, 0.0])


def _rows(q, *points):
    return np.array([q, *points], float)


def test_zero_height_changes_nothing():
    pts = _rows([0, 0, 0.2, 0], GRASP, PLACE)
    out = with_approach(["g", "p"], pts, [True, True], [True, True], 0.0)
    assert out.keys == ["g", "p"] and np.array_equal(out.points, pts) and out.index == [0, 1, 2]


def test_every_gripper_waypoint_is_approached_and_left_vertically():
    pts = _rows([0, 0, 0.2, 0], GRASP, PLACE)
    out = with_approach(["g", "p"], pts, [True, True], [True, True], H)
    assert out.keys == [ABOVE, "g", ABOVE, ABOVE, "p", ABOVE]
    assert out.stops == [True] * 6
    for k in (1, 3, 4, 6):  # above, after, above, after
        node = out.points[2] if k in (1, 3) else out.points[5]
        assert np.allclose(out.points[k], node + np.array([0, 0, H, 0]))
    assert out.index == [0, 2, 5]


def test_descending_agent_goes_straight_on():
    q = GRASP + np.array([0.005, 0.0, 0.03, 0.0])  # in the column above the grasp
    out = with_approach(["g"], _rows(q, GRASP), [True], [True], H)
    assert out.keys == ["g", ABOVE]


def test_lift_after_a_completed_grasp_then_approach_the_place():
    q = GRASP + np.array([0.0, 0.0, 0.01, 0.0])  # just closed on the cube, slightly risen
    out = with_approach(["p"], _rows(q, PLACE), [True], [True], H, last_gripper=GRASP)
    assert out.keys == [LIFT, ABOVE, "p", ABOVE]
    assert np.allclose(out.points[1], [GRASP[0], GRASP[1], GRASP[2] + H, 0.0])
    assert out.stops[0]  # the lift ends at rest: a straight vertical segment


def test_no_lift_once_above_the_column():
    q = GRASP + np.array([0.0, 0.0, H + 0.01, 0.0])
    out = with_approach(["p"], _rows(q, PLACE), [True], [True], H, last_gripper=GRASP)
    assert out.keys[0] == ABOVE


def test_non_gripper_points_are_kept_as_they_are():
    wait = np.array([0.1, 0.1, 0.3, 0.0])
    out = with_approach(
        ["<wait>", "p"], _rows([0, 0, 0.2, 0], wait, PLACE), [True, True], [False, True], H
    )
    assert out.keys == ["<wait>", ABOVE, "p", ABOVE]
    assert out.index == [0, 1, 3]


def test_pushed_aside_while_low_still_lifts_straight_up():
    q = GRASP + np.array([0.03, 0.0, 0.01, 0.0])  # 3 cm off the column, still low
    out = with_approach([], _rows(q), [], [], H, last_gripper=GRASP)
    assert out.keys == [LIFT]
    assert np.allclose(out.points[1], [q[0], q[1], GRASP[2] + H, 0.0])


def test_an_agent_that_overshot_below_its_waypoint_is_still_in_the_column():
    from goc_framework.planning.approach import BELOW, in_column

    below = PLACE - np.array([0.0, 0.0, 0.5 * BELOW, 0.0])  # sagged under its load
    assert in_column(below, PLACE, H)
    out = with_approach(["p"], _rows(below, PLACE), [True], [True], H)
    assert out.keys == ["p", ABOVE]  # goes on, not back up to the approach point
    far_below = PLACE - np.array([0.0, 0.0, 2 * BELOW, 0.0])
    assert not in_column(far_below, PLACE, H)
    aside = PLACE + np.array([0.03, 0.0, 0.01, 0.0])
    assert not in_column(aside, PLACE, H)

"""Clearance geometry of wait and park points (goc_framework.planning.problems.clearance)."""

from __future__ import annotations

import numpy as np
import pytest

from goc_framework.planning.problems.clearance import ball_intervals, first_clear, last_clear

ORIGIN = np.zeros(3)
X = np.array([1.0, 0.0, 0.0])


def test_ball_intervals_are_where_the_ray_is_inside() -> None:
    centres = np.array([[0.5, 0.0, 0.0], [0.5, 0.3, 0.0], [-0.2, 0.0, 0.0]])
    iv = ball_intervals(ORIGIN, X, centres, 0.1)
    np.testing.assert_allclose(iv, [[0.4, 0.6], [-0.3, -0.1]])  # the second ball is missed


def test_first_clear_walks_out_of_overlapping_balls_and_stops_at_the_target() -> None:
    centres = np.array([[0.0, 0.0, 0.0], [0.15, 0.0, 0.0]])
    np.testing.assert_allclose(first_clear(ORIGIN, X, centres, 0.1), [0.25, 0.0, 0.0])
    np.testing.assert_allclose(first_clear(ORIGIN, 0.2 * X, centres, 0.1), 0.2 * X)
    far = np.array([[0.0, 1.0, 0.0]])
    np.testing.assert_allclose(first_clear(ORIGIN, X, far, 0.1), ORIGIN)  # already clear: stay


def test_last_clear_is_the_last_point_of_the_approach_outside_the_balls() -> None:
    node, start = np.zeros(3), np.array([0.5, 0.0, 0.0])
    blocker = np.array([[0.0, 0.0, 0.04]])
    wait = last_clear(node, start, blocker, 0.08)
    assert np.linalg.norm(wait - blocker[0]) == pytest.approx(0.08)
    assert wait[1] == 0.0 and wait[2] == 0.0 and 0.0 < wait[0] < 0.5  # on the segment
    np.testing.assert_allclose(last_clear(node, start, np.array([[0.0, 1.0, 0.0]]), 0.08), node)
    inside = np.array([[0.5, 0.0, 0.0]])
    np.testing.assert_allclose(last_clear(node, start, inside, 0.08), start)  # wait where it is

"""Body poses from a top view: a handle's yaw over the full turn, points fixed in a body."""

from __future__ import annotations

import numpy as np
import pytest

from goc_framework.model.scene import parse_object
from goc_framework.perception.pose import body_point, handle_pose, rot2, symmetric_yaw, wrap

CONTAINER = parse_object(
    "container",
    {
        "kind": "cup",
        "size": [0.12, 0.12, 0.08],
        "position": [0.0, 0.0, 0.04],
        "handle": {"size": [0.14, 0.02, 0.03], "side": "+y"},
    },
)


def top_view(centre: np.ndarray, yaw: float, step: float = 0.003) -> np.ndarray:
    """Points ``(N, 2)`` [m] covering the container's footprint and its handle's."""
    g = np.arange(-0.06, 0.06 + 1e-9, step)
    body = np.array([(x, y) for x in g for y in g])
    hx, hy = np.meshgrid(np.arange(-0.01, 0.01 + 1e-9, step), np.arange(0.06, 0.2 + 1e-9, step))
    local = np.vstack([body, np.column_stack([hx.ravel(), hy.ravel()])])
    return centre[:2] + local @ rot2(yaw).T


@pytest.mark.parametrize("yaw", [0.0, 0.3, 1.9, -2.6, 3.1])
def test_the_handle_gives_the_yaw_over_the_full_turn(yaw: float) -> None:
    centre = np.array([0.12, -0.05, 0.04])
    psi, found = handle_pose(top_view(centre, yaw), CONTAINER)
    assert abs(float(wrap(psi - yaw))) < np.radians(0.5)
    assert np.linalg.norm(found - centre[:2]) < 0.002
    handle = body_point(centre, psi, np.array([0.0, 0.13, 0.025]))
    want = body_point(centre, yaw, np.array([0.0, 0.13, 0.025]))
    assert np.linalg.norm(handle - want) < 0.002  # 13 cm out: 0.5 degrees is 1.1 mm


def test_a_box_without_a_handle_keeps_the_symmetric_yaw_nearest_the_last() -> None:
    assert symmetric_yaw(0.1, None, np.pi / 2) == pytest.approx(0.1)
    assert symmetric_yaw(0.1, 1.6, np.pi / 2) == pytest.approx(0.1 + np.pi / 2)
    assert symmetric_yaw(0.1, -3.0, np.pi) == pytest.approx(0.1 - np.pi)


def test_a_hidden_far_wall_widens_the_centre_set_instead_of_moving_the_centre() -> None:
    centre, yaw = np.array([0.12, -0.05, 0.04]), 0.7
    points = top_view(centre, yaw)
    local = (points - centre[:2]) @ rot2(yaw)
    hidden = points[local[:, 1] > -0.03]  # a cup over the container hides its far 3 cm
    moved = handle_pose(hidden, CONTAINER, yaw)[1]
    assert np.linalg.norm(moved - centre[:2]) > 0.02  # from the visible far edge: 3 cm off
    kept = handle_pose(hidden, CONTAINER, yaw, prior_centre=centre[:2] + 0.001)[1]
    assert np.linalg.norm(kept - centre[:2]) < 0.002  # the last centre is still consistent


def test_with_a_last_yaw_nothing_seen_can_flip_the_body() -> None:
    centre, yaw = np.array([0.0, 0.1, 0.04]), -1.2
    points = top_view(centre, yaw)
    local = (points - centre[:2]) @ rot2(yaw)
    body = points[local[:, 1] <= 0.06]  # the handle wholly in the hand ...
    hx, hy = np.meshgrid(np.arange(-0.01, 0.0101, 0.003), np.arange(-0.2, -0.06, 0.003))
    leak = centre[:2] + np.column_stack([hx.ravel(), hy.ravel()]) @ rot2(yaw).T
    seen = np.vstack([body, leak])  # ... and something else just where a flipped one would be
    flipped, _ = handle_pose(seen, CONTAINER)
    assert abs(float(wrap(flipped - yaw - np.pi))) < np.radians(3.0)  # no last yaw: flipped
    psi, _ = handle_pose(seen, CONTAINER, yaw + 0.05, prior_centre=centre[:2])
    assert abs(float(wrap(psi - yaw))) <= np.radians(30.0)  # with one: within 30 deg, no flip

"""Keypoints from RGB-D frames: back-projection against known geometry, box centres."""

from __future__ import annotations

import numpy as np
import pytest

from goc_framework.errors import GocError
from goc_framework.task_file import load_task
from goc_framework.vision import RgbdPerception, backproject, box_centre
from goc_framework.world import Observation

K = np.array([[100.0, 0.0, 32.0], [0.0, 100.0, 24.0], [0.0, 0.0, 1.0]])
# camera 1 m above the origin looking straight down: world -> camera rotation
R = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
T = -R @ np.array([0.0, 0.0, 1.0])
E = np.hstack([R, T[:, None]])


def render_plane(height: float, shape=(48, 64)) -> np.ndarray:
    """Depth image of a horizontal plane at ``height`` seen by the camera above."""
    return np.full(shape, 1.0 - height)


def test_backprojection_recovers_the_plane_and_pixel_rays():
    depth = render_plane(0.2)
    pts = backproject(depth, K, E, np.ones(depth.shape, bool))
    assert np.allclose(pts[:, 2], 0.2)
    # pixel (u, v) = (0, 0): centre (0.5, 0.5) -> x = (0.5 - 32) * 0.8 / 100, y flipped
    assert np.allclose(pts[0], [(0.5 - 32) * 0.8 / 100, -(0.5 - 24) * 0.8 / 100, 0.2])


def test_box_centre_uses_the_top_face():
    rng = np.random.default_rng(0)
    half = np.array([0.02, 0.02, 0.02])
    top = np.column_stack([rng.uniform(-0.02, 0.02, (200, 2)), np.full(200, 0.04)])
    side = np.column_stack(
        [np.full(100, 0.02), rng.uniform(-0.02, 0.02, 100), rng.uniform(0, 0.04, 100)]
    )
    pts = np.vstack([top, side]) + np.array([0.3, -0.1, 0.0])
    centre = box_centre(pts, half, top_band=0.004)
    assert np.allclose(centre, [0.3, -0.1, 0.02], atol=3e-3)
    assert np.linalg.norm(pts.mean(axis=0) - [0.3, -0.1, 0.02]) > 5e-3  # the plain mean is off


def test_rgbd_without_frames_is_a_clear_error():
    src = RgbdPerception()
    src.reset(load_task("block_stacking"))
    obs = Observation(0.0, np.zeros((2, 4)), np.zeros((2, 4)), np.zeros(2, bool), {})
    with pytest.raises(GocError, match="camera frames"):
        src.observe(obs)

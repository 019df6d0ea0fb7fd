"""Keypoints from RGB-D frames: back-projection against known geometry, box centres."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from goc_framework.errors import GocError
from goc_framework.interfaces.world import Observation
from goc_framework.model.task_file import load_task
from goc_framework.perception.rgbd import RgbdPerception, backproject, box_centre, face_yaw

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


def _top_face(centre, half, yaw, n=400, seed=1):
    """Points of a box's top face ``(n, 3)``, uniformly spread, the box turned by ``yaw``."""
    rng = np.random.default_rng(seed)
    local = rng.uniform(-1.0, 1.0, (n, 2)) * half[:2]
    c, s = np.cos(yaw), np.sin(yaw)
    xy = local @ np.array([[c, s], [-s, c]]) + centre[:2]
    return np.column_stack([xy, np.full(n, centre[2] + half[2])])


@pytest.mark.parametrize("yaw", [0.0, 0.3, -0.6, 1.2])
def test_face_yaw_is_the_box_yaw_modulo_a_quarter_turn(yaw):
    half = np.array([0.02, 0.02, 0.02])
    pts = _top_face(np.zeros(3), half, yaw)
    k = (face_yaw(pts[:, :2], half) - yaw) / (np.pi / 2)
    assert k == pytest.approx(round(k), abs=0.03)


def test_a_partly_hidden_face_keeps_a_consistent_prior_and_follows_a_moved_box():
    half = np.array([0.02, 0.02, 0.02])
    centre = np.array([0.1, 0.2, 0.02])
    pts = _top_face(centre, half, 0.3)
    local_u = (pts[:, :2] - centre[:2]) @ np.array([np.cos(0.3), np.sin(0.3)])
    hidden = pts[local_u < 0.005]  # a gripper covers 40 % of the face
    biased = box_centre(hidden, half, top_band=0.004, yaw=0.3)  # no prior: the middle
    assert np.linalg.norm(biased[:2] - centre[:2]) > 4e-3
    kept = box_centre(hidden, half, top_band=0.004, prior=centre, yaw=0.3)
    assert np.allclose(kept, centre, atol=1e-3)
    moved = centre + np.array([0.03, 0.0, 0.0])  # the box was pushed: the prior is stale
    seen = box_centre(_top_face(moved, half, 0.3), half, 0.004, prior=centre, yaw=0.3)
    assert np.allclose(seen, moved, atol=2e-3)


def test_rgbd_waits_for_a_whole_view_of_a_moved_partly_hidden_box():
    from goc_framework.perception.rgbd import consistent

    half = np.array([0.02, 0.02, 0.02])
    old, new = np.array([0.1, 0.2, 0.02]), np.array([0.16, 0.2, 0.02])
    pts = _top_face(new, half, 0.0)
    partial = pts[pts[:, 0] < new[0] + 0.005]
    assert consistent(pts, half, 0.004, new, yaw=0.0)
    assert not consistent(partial, half, 0.004, old, yaw=0.0)  # it moved
    src = RgbdPerception()
    src.last, src.yaw = {"red": old}, {"red": 0.0}
    assert src._centre("red", partial, half, conf=0.6) is None  # biased: not observed
    seen = src._centre("red", pts, half, conf=1.0)
    assert np.allclose(seen, new, atol=2e-3)


def _hide_half(frames: dict, body_id: int) -> tuple[dict, float]:
    """``frames`` with every other pixel of body ``body_id`` (a checkerboard) relabelled as
    background in each camera's segmentation; returns them and the share of its pixels left."""
    cams, kept, total = {}, 0, 0
    for name, cam in frames["cameras"].items():
        seg = np.array(cam["segmentation"])
        mine = seg == body_id
        rows, cols = np.indices(seg.shape)
        hidden = mine & ((rows + cols) % 2 == 0)
        total, kept = total + int(mine.sum()), kept + int((mine & ~hidden).sum())
        seg[hidden] = -1
        cams[name] = {**cam, "segmentation": seg}
    return {**frames, "cameras": cams}, kept / total


@pytest.mark.parametrize(("min_visible", "seen"), [(0.6, False), (0.4, True)])
def test_rgbd_drops_a_body_seen_less_than_min_visible_of_its_best(
    min_visible: float, seen: bool
) -> None:
    """Half of a cube's pixels hidden: below ``min_visible = 0.6`` of the most seen it is not
    observed; above ``0.4`` it is, with that share as its confidence (the rest unchanged)."""
    from goc_framework import registry

    task = load_task("block_stacking")
    world = registry.create("env", "kinematic", cameras=True, num_cameras=2)
    first = world.reset(task, 0)
    src = RgbdPerception(min_visible=min_visible)
    src.reset(task)
    whole = src.observe(first)
    assert whole.keypoint_confidence["red"] == 1.0
    frames, share = _hide_half(first.frames, int(first.frames["objects"]["red"]["id"]))
    assert 0.45 < share < 0.55, share
    est = src.observe(dataclasses.replace(first, t=0.05, frames=frames))
    assert ("red" in est.keypoints) is seen
    if seen:
        assert est.keypoint_confidence["red"] == pytest.approx(share, abs=0.02)
        assert np.linalg.norm(est.keypoints["red"] - whole.keypoints["red"]) < 2e-3
    for other in ("green", "blue"):
        assert est.keypoint_confidence[other] == 1.0

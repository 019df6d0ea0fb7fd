"""The kinematic world's renderer: depth against geometry, segmentation, rgbd on its frames."""

from __future__ import annotations

import numpy as np
import pytest
from goc_kinematic.render import Box, Camera, intrinsic, look_at, render
from goc_kinematic.world import KinematicWorld

from goc_framework.errors import ConfigError
from goc_framework.model.task_file import load_task
from goc_framework.perception.rgbd import RgbdPerception, backproject


def down_camera(height: float = 1.0, size: int = 64) -> Camera:
    return Camera(
        "down",
        intrinsic(size, size, np.deg2rad(40)),
        look_at([0, 0, height], [0, 0, 0]),
        size,
        size,
    )


def test_depth_of_a_box_seen_from_above_is_its_top_face() -> None:
    cam = down_camera()
    box = Box(
        np.array([0.02, -0.01, 0.05]), np.array([0.04, 0.03, 0.05]), np.eye(3), 7, (255, 0, 0)
    )
    frame = render(cam, [box], [], table_height=0.0)
    seg, depth = frame["segmentation"], frame["depth"]
    assert np.allclose(depth[seg == 7], 1.0 - 0.10)  # top face at z = 0.1
    assert np.allclose(depth[seg == 1], 1.0)  # the table at z = 0
    pts = backproject(depth, frame["intrinsic"], frame["extrinsic"], seg == 7)
    assert np.all(np.abs(pts[:, 0] - 0.02) <= 0.04 + 1e-9)
    assert np.all(np.abs(pts[:, 1] + 0.01) <= 0.03 + 1e-9)
    # pixel footprint matches the face: 8 x 6 cm at 0.9 m with f = 32 / tan(20 deg)
    f = frame["intrinsic"][0, 0]
    assert abs((seg == 7).sum() - (0.08 * f / 0.9) * (0.06 * f / 0.9)) < 0.15 * (seg == 7).sum()


def test_the_nearer_box_wins_and_ids_are_kept() -> None:
    cam = down_camera()
    low = Box(np.array([0.0, 0.0, 0.02]), np.full(3, 0.02), np.eye(3), 5, (0, 255, 0))
    high = Box(np.array([0.0, 0.0, 0.2]), np.full(3, 0.01), np.eye(3), 6, (0, 0, 255))
    frame = render(cam, [high, low], [], table_height=0.0)
    seg = frame["segmentation"]
    assert (seg == 6).any() and (seg == 5).any()
    centre = seg[32, 32]
    assert centre == 6 and np.isclose(frame["depth"][32, 32], 1.0 - 0.21)
    assert np.all(frame["rgb"][seg == 6][:, 2] > 0) and np.all(frame["rgb"][seg == 6][:, :2] == 0)


def test_world_frames_have_the_camera_format_and_cameras_are_off_by_default() -> None:
    task = load_task("block_stacking")
    assert KinematicWorld().reset(task, 0).frames == {}
    obs = KinematicWorld(cameras=True, camera_size=96, num_cameras=2).reset(task, 0)
    assert set(obs.frames) == {"cameras", "objects"}
    assert set(obs.frames["cameras"]) == {"front", "back"}
    for cam in obs.frames["cameras"].values():
        assert cam["rgb"].shape == (96, 96, 3) and cam["rgb"].dtype == np.uint8
        assert cam["depth"].shape == (96, 96) and cam["segmentation"].shape == (96, 96)
        assert cam["intrinsic"].shape == (3, 3) and cam["extrinsic"].shape == (3, 4)
    ids = {n: o["id"] for n, o in obs.frames["objects"].items()}
    assert set(ids) == {"red", "green", "blue"} and len(set(ids.values())) == 3
    assert np.allclose(obs.frames["objects"]["red"]["half"], 0.02)


@pytest.mark.parametrize("seed", [0, 1])
def test_rgbd_centroids_from_the_renderer_are_within_a_few_mm(seed) -> None:
    task = load_task("block_stacking")
    obs = KinematicWorld(cameras=True).reset(task, seed)
    src = RgbdPerception()
    src.reset(task)
    seen = src.observe(obs)
    for name in ("red", "green", "blue"):
        err = np.linalg.norm(seen.keypoints[name] - obs.keypoints[name])
        assert err < 0.004, f"{name}: {1e3 * err:.1f} mm"


def test_a_gripper_occludes_what_lies_under_it() -> None:
    task = load_task("block_stacking")
    world = KinematicWorld(cameras=True)
    obs = world.reset(task, 0)
    red = obs.frames["objects"]["red"]["id"]
    before = (obs.frames["cameras"]["front"]["segmentation"] == red).sum()
    world._state.q[0, :3] = obs.keypoints["red"]  # its box stands 6 mm over the centre
    after = (world._view.frames(world._state)["cameras"]["front"]["segmentation"] == red).sum()
    assert after < 0.8 * before


def test_bad_camera_settings_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="num_cameras must be 1 or 2"):
        KinematicWorld(cameras=True, num_cameras=3)
    with pytest.raises(ConfigError, match="camera_size"):
        KinematicWorld(cameras=True, camera_size=8)

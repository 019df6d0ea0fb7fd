"""numpy <-> ROS 2 message conversions of goc_bag: exact round trips, rotations, topics."""

from __future__ import annotations

import numpy as np
import pytest
from goc_bag import messages as msg
from goc_bag.topics import Topics
from goc_bag.writer import camera_pose, tool_pose

from goc_framework.errors import ConfigError, GocError


def _roundtrip(m):
    return msg.deserialize(msg.serialize(m), m.__msgtype__)


def test_images_round_trip_exactly() -> None:
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    seg = rng.integers(-3, 1000, (5, 7))
    back = _roundtrip(msg.image(rgb, "rgb8", 10, "cam"))
    assert back.step == 21 and back.header.frame_id == "cam"
    np.testing.assert_array_equal(msg.rgb(back), rgb)
    got = msg.image_array(_roundtrip(msg.image(seg, "32SC1", 10, "cam")))
    np.testing.assert_array_equal(got, seg)
    bgr = _roundtrip(msg.image(rgb[..., ::-1], "bgr8", 10, "cam"))
    np.testing.assert_array_equal(msg.rgb(bgr), rgb)


def test_millimetre_depth_reads_back_bit_for_bit() -> None:
    mm = np.random.default_rng(1).integers(0, 4000, (6, 4)).astype(float)
    depth = mm * msg.MM  # how a simulated RealSense's 16-bit depth becomes metres
    assert msg.depth_encoding(depth, "auto") == "16UC1"
    back = msg.depth(_roundtrip(msg.depth_image(depth, "16UC1", 0, "c")))
    assert back.dtype == np.float64
    assert np.array_equal(back, depth)


def test_float_depth_is_32fc1_within_float32_round_off() -> None:
    depth = np.random.default_rng(2).uniform(0.2, 2.0, (6, 4))
    assert msg.depth_encoding(depth, "auto") == "32FC1"
    back = msg.depth(_roundtrip(msg.depth_image(depth, "32FC1", 0, "c")))
    assert np.abs(back - depth).max() <= 2.0**-24 * 2.0  # half an ulp of float32 at 2 m
    assert not np.array_equal(back, depth)


def test_non_finite_float_depth_reads_as_no_return() -> None:
    depth = np.array([[np.nan, np.inf], [1.5, 0.0]])
    back = msg.depth(msg.depth_image(depth, "32FC1", 0, "c"))
    np.testing.assert_array_equal(back, [[0.0, 0.0], [1.5, 0.0]])


def test_unsupported_encoding_and_short_data_are_errors() -> None:
    m = msg.image(np.zeros((2, 2, 3), np.uint8), "rgb8", 0, "cam")
    m.encoding = "yuv422"
    with pytest.raises(GocError, match="yuv422"):
        msg.image_array(m)
    short = msg.image(np.zeros((2, 2), np.float32), "32FC1", 0, "cam")
    short.data = short.data[:5]
    with pytest.raises(GocError, match="too few"):
        msg.depth(short)


def test_camera_info_holds_k_p_and_size() -> None:
    k = np.array([[100.0, 0, 32], [0, 101.0, 24], [0, 0, 1]])
    info = _roundtrip(msg.camera_info(k, (48, 64), 5, "cam_optical"))
    assert (info.height, info.width, info.header.frame_id) == (48, 64, "cam_optical")
    np.testing.assert_array_equal(np.reshape(info.k, (3, 3)), k)
    np.testing.assert_array_equal(np.reshape(info.p, (3, 4))[:, :3], k)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def test_quaternions_round_trip_rotations() -> None:
    rng = np.random.default_rng(3)
    special = [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])]
    for rot in special + [_random_rotation(rng) for _ in range(50)]:
        q = msg.quaternion(rot)
        assert np.isclose(np.linalg.norm(q), 1.0)
        np.testing.assert_allclose(msg.rotation(q), rot, atol=1e-12)


def test_transform_round_trip_and_camera_pose_inverts_the_extrinsic() -> None:
    rng = np.random.default_rng(4)
    extrinsic = np.hstack([_random_rotation(rng), rng.normal(size=(3, 1))])
    pose = camera_pose(extrinsic)
    point = rng.normal(size=3)
    in_cam = extrinsic[:, :3] @ point + extrinsic[:, 3]
    np.testing.assert_allclose(pose[:, :3] @ in_cam + pose[:, 3], point, atol=1e-12)
    back = msg.pose(_roundtrip(msg.transform("world", "cam", pose, 7)))
    np.testing.assert_allclose(back, pose, atol=1e-12)


def test_tool_pose_is_the_tilt_about_x() -> None:
    pose = tool_pose(np.array([0.1, 0.2, 0.3, np.pi / 2]))
    np.testing.assert_allclose(pose[:, 3], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(pose[:, :3] @ [0, 1, 0], [0, 0, 1], atol=1e-15)


def test_topics_templates_and_camera_discovery() -> None:
    topics = Topics()
    assert topics.camera("depth", "left") == "/left/aligned_depth_to_color/image_raw"
    assert topics.tool("a0") == "a0/tool"
    found = topics.cameras_in(["/b/color/image_raw", "/a/color/image_raw", "/joint_states"])
    assert found == ["a", "b"]
    with pytest.raises(ConfigError, match="unknown topic key"):
        Topics.from_config({"colour": "/x"})
    with pytest.raises(ConfigError, match="camera"):
        Topics.from_config({"color": "/rgb"})

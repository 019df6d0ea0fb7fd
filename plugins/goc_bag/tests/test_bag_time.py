"""Time in a bag: frames paired by header stamp, transforms and joints read at any stamp.

Oracles: pairings known by construction, products of the transforms written, linear motion
whose midpoints are known exactly, and rosbags' own deserialiser for header stamps.
"""

from __future__ import annotations

import numpy as np
import pytest
from goc_bag import messages as msg
from goc_bag.reader import header_stamp
from goc_bag.series import JointSeries
from goc_bag.sync import latest_at, nearest_within, pair_by_stamp
from goc_bag.tfbuffer import TfBuffer

from goc_framework.errors import GocError

MS = 1_000_000


def test_frames_pair_with_their_own_partner_through_drops_and_lags() -> None:
    rng = np.random.default_rng(0)
    period = 33 * MS
    color = [k * period for k in range(60)]
    lag = rng.integers(-8 * MS, 8 * MS, 60)  # depth stamped up to 8 ms either side
    depth = [c + int(d) for c, d in zip(color, lag, strict=True)]
    dropped_color, dropped_depth = {7, 8, 30}, {15, 44}
    c = [s for k, s in enumerate(color) if k not in dropped_color]
    d = [s for k, s in enumerate(depth) if k not in dropped_depth]
    got = pair_by_stamp(c, d, 15 * MS)
    want = [
        (c.index(color[k]), d.index(depth[k]))
        for k in range(60)
        if k not in dropped_color and k not in dropped_depth
    ]
    assert list(got.pairs) == want
    assert sorted(c[i] for i in got.lone_first) == sorted(color[k] for k in dropped_depth)
    assert sorted(d[j] for j in got.lone_second) == sorted(depth[k] for k in dropped_color)


def test_a_frame_further_than_the_slop_has_no_partner() -> None:
    got = pair_by_stamp([0, 100 * MS], [20 * MS, 101 * MS], 15 * MS)
    assert got.pairs == ((1, 1),) and got.lone_first == (0,) and got.lone_second == (0,)
    assert nearest_within([0, 10, 30], 24, 5) is None and nearest_within([0, 10, 30], 27, 5) == 2
    assert latest_at([0, 10, 30], 9) == 0 and latest_at([0, 10, 30], -1) is None


@pytest.mark.parametrize("stamp", [0, 1, 999_999_999, 1_766_000_000_123_456_789])
def test_header_stamps_are_read_without_decoding_the_image(stamp: int) -> None:
    raw = msg.serialize(msg.image(np.zeros((4, 5, 3), np.uint8), "rgb8", stamp, "cam"))
    assert header_stamp(raw) == msg.stamp_ns(msg.deserialize(raw, msg.IMAGE)) == stamp
    with pytest.raises(ValueError, match="too few"):
        header_stamp(raw[:10])


def pose(yaw: float, t: tuple[float, float, float]) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0, t[0]], [s, c, 0, t[1]], [0, 0, 1, t[2]]], float)


def product(*poses: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    for p in poses:
        out = out @ np.vstack([p, [0, 0, 0, 1]])
    return out[:3]


def buffer_with_chain() -> TfBuffer:
    tf = TfBuffer(tolerance=0.01)
    tf.add(msg.transform("world", "base", pose(0.3, (1, 0, 0)), 0), static=True)
    for k in range(3):  # base -> arm turns and slides; arm -> tool slides
        s = k * 100 * MS
        tf.add(msg.transform("base", "arm", pose(0.1 * k, (0, 0.1 * k, 0)), s), static=False)
        tf.add(msg.transform("arm", "tool", pose(0.0, (0.2 * k, 0, 0.5)), s), static=False)
    tf.add(msg.transform("world", "camera", pose(-1.0, (0, 0, 2)), 0), static=True)
    return tf


def test_a_chain_at_its_sample_stamps_is_the_product_of_its_transforms() -> None:
    tf = buffer_with_chain()
    for k in range(3):
        want = product(
            pose(0.3, (1, 0, 0)), pose(0.1 * k, (0, 0.1 * k, 0)), pose(0.0, (0.2 * k, 0, 0.5))
        )
        np.testing.assert_array_almost_equal(tf.lookup("world", "tool", k * 100 * MS), want, 12)
    # across the tree: the tool seen from the camera
    cam = np.linalg.inv(np.vstack([pose(-1.0, (0, 0, 2)), [0, 0, 0, 1]]))[:3]
    want = product(cam, tf.lookup("world", "tool", 0))
    np.testing.assert_array_almost_equal(tf.lookup("camera", "tool", 0), want, 12)


def test_between_samples_a_transform_is_interpolated() -> None:
    tf = buffer_with_chain()
    mid = tf.lookup("arm", "tool", 50 * MS)  # halfway between x = 0 and 0.2
    np.testing.assert_array_almost_equal(mid, pose(0.0, (0.1, 0, 0.5)), 9)
    turned = tf.lookup("base", "arm", 150 * MS)  # halfway: yaw 0.15
    np.testing.assert_array_almost_equal(turned[:, :3], pose(0.15, (0, 0, 0))[:, :3], 9)


def test_lookups_past_the_samples_or_across_trees_are_named() -> None:
    tf = buffer_with_chain()
    with pytest.raises(
        GocError, match=r"no transform of 'tool' in 'arm' within 0.01 s of t = 0.300 s"
    ):
        tf.lookup("world", "tool", 300 * MS)
    np.testing.assert_array_almost_equal(  # within the tolerance: the last sample
        tf.lookup("arm", "tool", 205 * MS), tf.lookup("arm", "tool", 200 * MS), 12
    )
    tf.add(msg.transform("map", "robot", pose(0, (0, 0, 0)), 0), static=True)
    with pytest.raises(GocError, match=r"no chain of tf transforms joins 'world' and 'robot'"):
        tf.lookup("world", "robot", 0)
    with pytest.raises(GocError, match=r"'tool' has two parents, 'arm' and 'world'"):
        tf.add(msg.transform("world", "tool", pose(0, (0, 0, 0)), 0), static=False)


def test_joints_read_at_any_stamp_within_the_tolerance() -> None:
    js = JointSeries(tolerance=0.01)
    js.add(0, ["a", "b"], [0.0, 1.0], [1.0, float("nan")])
    js.add(100 * MS, ["a"], [0.5], [1.0])
    js.add(200 * MS, ["a", "b"], [1.0, 3.0], [1.0, float("nan")])
    assert js.at("a", 50 * MS) == (0.25, 1.0)
    assert js.at("b", 100 * MS) == (2.0, pytest.approx(float("nan"), nan_ok=True))
    assert js.at("a", 200 * MS) == (1.0, 1.0)  # a sample, exactly
    assert js.at("a", 205 * MS) == (1.0, 1.0) and js.at("a", 215 * MS) is None
    assert js.at("c", 0) is None and js.positions(["a", "c"], 0) == {"a": 0.0}

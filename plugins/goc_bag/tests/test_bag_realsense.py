"""The ``realsense`` recording profile: a real robot's topics, a RealSense camera's artefacts,
and the replay of such a bag with the color segmenter (the sample bag is CI's case)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from goc_bag import messages as msg
from goc_bag.perception import ReplayPerception
from goc_bag.realsense import RealsenseNoise, edge_pixels
from goc_bag.world import ReplayWorld
from goc_bag.writer import BagRecorder
from rosbags.highlevel import AnyReader

from goc_framework import registry
from goc_framework.errors import ConfigError, GocError
from goc_framework.experiments.episode import run_episode
from goc_framework.model.task_file import load_task

SAMPLE = (
    Path(__file__).resolve().parents[3] / "tests" / "data" / "realsense" / "block_stacking.mcap"
)
TASK = load_task("block_stacking")
REALSENSE_TOPICS = {
    "/front/color/image_raw",
    "/front/aligned_depth_to_color/image_raw",
    "/front/color/camera_info",
    "/tf_static",
    "/tf",
    "/joint_states",
}


def planner():
    return registry.create(
        "planner",
        "goc_mpc",
        waypoint_solver=registry.create("waypoint", "sqp"),
        timing_solver=registry.create("timing", "varpro"),
        horizon_solver=registry.create("horizon", "piqp"),
    )


def test_the_sample_bag_holds_a_real_robots_topics_only() -> None:
    with AnyReader([SAMPLE]) as reader:
        topics = {c.topic for c in reader.connections}
        assert topics == REALSENSE_TOPICS  # no segmentation, keypoints, scene or decisions
        depth = next(c for c in reader.connections if "aligned_depth" in c.topic)
        raw = next(reader.messages(connections=[depth]))
        image = reader.deserialize(raw[2], depth.msgtype)
    assert image.encoding == "16UC1"
    d = msg.depth(image)
    assert np.allclose(d * 1000, np.round(d * 1000))  # 1 mm quantisation
    holes = d == 0
    assert 0 < holes.mean() < 0.1  # a few holes, mostly at edges


def test_the_sample_bag_replays_with_the_color_segmenter_and_completes_the_graph() -> None:
    world = ReplayWorld(str(SAMPLE), task="block_stacking")
    perception = ReplayPerception("rgbd", {"segmenter": "color"})
    result = run_episode(world, perception, planner(), TASK, 0, 60.0)
    m = result.metrics
    assert m["planner_status"] == "done" and m["backtracks"] == 0
    nodes = {e["node"] for r in result.records for e in r.events if e["type"] == "progress"}
    assert nodes == set(TASK.nodes)
    assert m["world"]["judged_on"] == "graph"  # no truth in a real robot's bag
    assert m["success"], m["reason"]  # the graph completed on the estimates
    assert m["perception"]["segmenter"] == "color"


def test_the_sample_bag_cannot_be_replayed_with_the_sim_segmenter() -> None:
    world = ReplayWorld(str(SAMPLE), task="block_stacking")
    with pytest.raises(GocError, match=r"no segmentation id for object .*segmenter=color does"):
        run_episode(world, ReplayPerception("rgbd"), planner(), TASK, 0, 60.0)


def test_depth_noise_grows_with_the_square_of_the_range() -> None:
    noise = RealsenseNoise(depth_noise=0.002, edge_holes=0.0, dropout=0.0)
    rng = np.random.default_rng(0)
    spreads = []
    for z in (0.5, 1.0, 2.0):
        flat = np.full((200, 200), z)
        spreads.append(float(np.std(noise.depth(flat, rng) - z)))
    assert spreads[0] == pytest.approx(0.0005, rel=0.15)  # 2 mm (z / 1 m)^2, quantised
    assert spreads[2] == pytest.approx(0.008, rel=0.05)
    assert spreads[2] / spreads[1] == pytest.approx(4.0, rel=0.1)


def test_holes_fall_on_depth_edges_and_rgb_noise_has_its_spread() -> None:
    depth = np.full((60, 60), 1.0)
    depth[20:40, 20:40] = 0.9  # a box 10 cm in front of the table
    noise = RealsenseNoise(depth_noise=0.0, edge_holes=1.0, dropout=0.0, rgb_noise=3.0)
    rng = np.random.default_rng(1)
    out = noise.depth(depth, rng)
    edges = edge_pixels(depth, noise.edge_jump)
    assert (
        np.array_equal(out == 0, edges) and edges.sum() == (4 * 20 - 4) + 4 * 20
    )  # the box's rim and the ring around it
    rgb = noise.rgb(np.full((100, 100, 3), 128, np.uint8), rng)
    assert rgb.dtype == np.uint8 and np.std(rgb.astype(float)) == pytest.approx(3.0, rel=0.1)


def test_a_bad_profile_or_artefact_names_the_key(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"record\.profile='kinect'; valid: goc, realsense"):
        BagRecorder(tmp_path / "a.mcap", ["left"], {}, profile="kinect")
    with pytest.raises(ConfigError, match=r"record\.realsense: unknown key\(s\) \['speckle'\]"):
        RealsenseNoise.from_config({"speckle": 1})
    with pytest.raises(ConfigError, match=r"record\.realsense\.dropout=2\.0 must lie in \[0, 1\]"):
        RealsenseNoise.from_config({"dropout": 2})


def test_a_bag_without_metadata_takes_the_margins_it_is_given(
    caplog: pytest.LogCaptureFixture,
) -> None:
    world = ReplayWorld(str(SAMPLE), task="block_stacking", margins={"min_distance": 0.1})
    with caplog.at_level("WARNING", logger="goc_bag.world"):
        world.reset(TASK, 0)
    assert world.margins == {"min_distance": 0.1}  # no metadata: the given ones
    assert not [r for r in caplog.records if "margins are unknown" in r.getMessage()]
    world.close()
    bare = ReplayWorld(str(SAMPLE), task="block_stacking")
    with caplog.at_level("WARNING", logger="goc_bag.world"):
        bare.reset(TASK, 0)
    assert bare.margins == {}
    assert [r for r in caplog.records if "give replay.margins" in r.getMessage()]
    bare.close()

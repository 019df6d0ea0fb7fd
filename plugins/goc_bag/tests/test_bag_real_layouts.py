"""A real robot's recording replays faithfully: bags written with rosbags' own writer in the
``realsense2_camera`` + ``robot_state_publisher`` layout (:mod:`real_layout`), one real-world
trait at a time, each replayed against the ideal bag of the same content.

The oracle is the ideal bag's replay: the same nodes complete in the same order, each within
one frame of the ideal's time. Each variant also checks that what the reader took from the
bag is what was written (the misreads of each trait: colour paired with the wrong depth,
``q = 0`` from a chain of links, grippers never closing, images not decoded).
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from goc_bag.arms import ArmSpec
from goc_bag.perception import ReplayPerception
from goc_bag.reader import Bag
from goc_bag.topics import Topics
from goc_bag.world import ReplayWorld
from real_layout import Layout, Source, read_source, with_tail, write_real_bag

from goc_framework import registry
from goc_framework.errors import ConfigError, GocError
from goc_framework.experiments.episode import run_episode
from goc_framework.model.task_file import load_task

SAMPLE = (
    Path(__file__).resolve().parents[3] / "tests" / "data" / "realsense" / "block_stacking.mcap"
)
TASK = load_task("block_stacking")
AGENTS = ["left", "right"]
FRAME = 0.05
"""The recording's frame period [s]."""
WALL_CLOCK = 1_766_000_000 * 10**9
"""A driver's stamps: nanoseconds since 1970 (December 2025)."""
CHAIN = {
    "source": "tf",
    "tool_frame": "{agent}_tool0",
    "gripper_joints": ["{agent}_panda_finger_joint1", "{agent}_panda_finger_joint2"],
    "closed_below": 0.039,
}
PANDA = {"urdf": "panda", "prefix": "{agent}_"}
VARIANTS: dict[str, tuple[Layout, dict[str, Any]]] = {
    "vendor_types": (Layout(vendor=True), {}),
    "depth_after_color": (Layout(depth_lag_ns=6_000_000), {}),
    "dropped_color_frame": (Layout(drop_color=(30,)), {}),
    "wall_clock_stamps": (Layout(epoch_ns=WALL_CLOCK), {}),
    "five_link_tf_chain": (Layout(arm="chain"), {"arm": CHAIN}),
    "joint_states_and_urdf": (Layout(arm="urdf"), {"arm": PANDA}),
    "jpeg_and_compressed_depth": (Layout(color="jpeg", depth="compressedDepth"), {}),
    "bgr8": (Layout(color="bgr8"), {}),
    "distorted_camera": (Layout(distortion=(-0.08, 0.02, 0.0, 0.0, 0.0)), {}),
}


@pytest.fixture(scope="module")
def source() -> Source:
    return read_source(SAMPLE)


@pytest.fixture(scope="module")
def bags(source: Source, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("real")
    out = {"ideal": write_real_bag(source, root / "ideal", Layout(vendor=False))}
    for name, (layout, _) in VARIANTS.items():
        out[name] = write_real_bag(source, root / name, layout)
    return out


def planner() -> Any:
    return registry.create(
        "planner",
        "goc_mpc",
        waypoint_solver=registry.create("waypoint", "sqp"),
        timing_solver=registry.create("timing", "varpro"),
        horizon_solver=registry.create("horizon", "piqp"),
    )


def replay(path: Path, **kwargs: Any) -> list[tuple[str, str, float]]:
    """The replay's events as ``(type, node, t)`` (the colour segmenter on the frames)."""
    world = ReplayWorld(str(path), task="block_stacking", margins={}, **kwargs)
    result = run_episode(
        world, ReplayPerception("rgbd", {"segmenter": "color"}), planner(), TASK, 0, 600.0
    )
    return [(e["type"], str(e.get("node")), r.t) for r in result.records for e in r.events]


def same_within_a_frame(
    got: list[tuple[str, str, float]], want: list[tuple[str, str, float]]
) -> None:
    assert [e[:2] for e in got] == [e[:2] for e in want]
    late = [(g, w) for g, w in zip(got, want, strict=True) if abs(g[2] - w[2]) > FRAME + 1e-6]
    assert not late, f"decisions more than a frame apart: {late}"


def test_the_ideal_bag_replays_like_the_projects_own_recording(bags: dict[str, Path]) -> None:
    own = replay(SAMPLE)
    ideal = replay(bags["ideal"], profile="realsense")
    assert {e[1] for e in own if e[0] == "progress"} == set(TASK.nodes)  # the whole graph
    assert ideal == own  # and nothing more in the frames the camera streams on


@pytest.fixture(scope="module")
def ideal_events(bags: dict[str, Path]) -> list[tuple[str, str, float]]:
    return replay(bags["ideal"], profile="realsense")


@pytest.mark.parametrize("name", list(VARIANTS))
def test_each_real_trait_gives_the_ideal_decisions(
    name: str, bags: dict[str, Path], ideal_events: list[tuple[str, str, float]]
) -> None:
    _, options = VARIANTS[name]
    # the recording's world gave no tool orientations, so neither may the replay of an arm
    # read from tf or joints (which gives them by default: see the test below)
    rotations = {"tool_rotations": False} if "arm" in options else {}
    got = replay(bags[name], profile="realsense", **options, **rotations)
    same_within_a_frame(got, ideal_events)
    assert {e[1] for e in got if e[0] == "progress"} == set(TASK.nodes)


def test_arms_give_the_tools_orientations_as_the_ideal_bag_given_them_does(
    bags: dict[str, Path],
) -> None:
    # a real arm's tf and URDF carry its tool's orientation: the replay uses it by default,
    # as the ideal bag does when told that its tool frames carry theirs
    with_rotations = replay(bags["ideal"], profile="realsense", tool_rotations=True)
    for name in ("five_link_tf_chain", "joint_states_and_urdf"):
        same_within_a_frame(
            replay(bags[name], profile="realsense", **VARIANTS[name][1]), with_rotations
        )


def read(path: Path, arm: dict[str, Any] | None = None) -> tuple[Bag, list[Any]]:
    specs = {a: ArmSpec.from_config(a, None, arm) for a in AGENTS} if arm else None
    bag = Bag(path, Topics.from_config({}, "realsense"), AGENTS, arms=specs)
    steps = list(bag.steps())
    bag.close()
    return bag, steps


def source_q(src: Source, k: int) -> np.ndarray:
    return np.array([[src.joints[k][f"{a}/{x}"] for x in ("x", "y", "z", "theta")] for a in AGENTS])


def test_vendor_topics_are_skipped_and_listed(bags: dict[str, Path], caplog: Any) -> None:
    with caplog.at_level(logging.INFO, logger="goc_bag.reader"):
        bag, steps = read(bags["vendor_types"])
    skipped = {s["topic"]: s["type"] for s in bag.report["skipped_topics"]}
    assert skipped["/camera/camera/color/metadata"] == "realsense2_camera_msgs/msg/Metadata"
    assert skipped["/camera/camera/extrinsics/depth_to_color"] == (
        "realsense2_camera_msgs/msg/Extrinsics"
    )
    assert any("realsense2_camera_msgs/msg/Metadata" in r.getMessage() for r in caplog.records)
    assert len(steps) == len(with_tail(read_source(SAMPLE), 10).stamps)


def test_frames_pair_by_header_stamp_not_by_log_order(
    bags: dict[str, Path], source: Source
) -> None:
    src = with_tail(source, 10)
    _, steps = read(bags["depth_after_color"])
    assert len(steps) == len(src.stamps) and steps[0].t == 0.0
    dropped, steps = read(bags["dropped_color_frame"])
    assert dropped.report["cameras"]["camera"]["depth_without_color"] == 1
    assert len(steps) == len(src.stamps) - 1
    for step in steps:  # every colour frame with its own depth frame, none with a neighbour's
        k = src.stamps.index(step.stamp)
        assert np.array_equal(step.frames["cameras"]["camera"]["rgb"], src.rgb[k])
        assert np.array_equal(step.frames["cameras"]["camera"]["depth"], src.depth_mm[k] * 1e-3)


def test_wall_clock_stamps_start_the_episode_at_zero(bags: dict[str, Path]) -> None:
    _, steps = read(bags["wall_clock_stamps"])
    assert steps[0].t == 0.0 and steps[0].stamp == WALL_CLOCK
    assert steps[-1].t == pytest.approx(FRAME * (len(steps) - 1))


@pytest.mark.parametrize(
    ("name", "arm"), [("five_link_tf_chain", CHAIN), ("joint_states_and_urdf", PANDA)]
)
def test_arms_read_through_a_chain_or_the_urdf_are_the_recorded_ones(
    name: str, arm: dict[str, Any], bags: dict[str, Path], source: Source
) -> None:
    src = with_tail(source, 10)
    _, steps = read(bags[name], arm)
    closed = np.array(
        [[src.joints[k][f"{a}/gripper"] > 0.5 for a in AGENTS] for k in range(len(steps))]
    )
    got = np.array([s.closed for s in steps])
    assert np.array_equal(got, closed) and closed.any()  # the fingers close and open again
    for k, step in enumerate(steps):
        np.testing.assert_allclose(step.q, source_q(src, k), atol=2e-5)
        assert step.rotations is not None
        np.testing.assert_allclose(step.rotations[:, :, 2], [[0, 0, -1]] * 2, atol=1e-4)


def test_compressed_and_bgr_images_decode_to_the_recorded_frames(
    bags: dict[str, Path], source: Source
) -> None:
    src = with_tail(source, 10)
    _, jpeg = read(bags["jpeg_and_compressed_depth"])
    _, bgr = read(bags["bgr8"])
    for k, (a, b) in enumerate(zip(jpeg, bgr, strict=True)):
        cam_a, cam_b = a.frames["cameras"]["camera"], b.frames["cameras"]["camera"]
        assert np.array_equal(cam_a["depth"], src.depth_mm[k] * 1e-3)  # png: lossless
        assert np.abs(cam_a["rgb"].astype(int) - src.rgb[k]).mean() < 3.0  # jpeg, quality 95
        assert np.array_equal(cam_b["rgb"], src.rgb[k])


def test_a_distorted_camera_is_undistorted_to_its_pinhole_image(
    bags: dict[str, Path], source: Source
) -> None:
    _, steps = read(bags["distorted_camera"])
    cam = steps[0].frames["cameras"]["camera"]
    inner = (slice(16, 80), slice(16, 80))  # away from the rim the lens pushed out of view
    depth, want = cam["depth"][inner], source.depth_mm[0][inner] * 1e-3
    assert np.mean(np.isclose(depth, want, atol=0.002)) > 0.97
    assert np.abs(cam["rgb"][inner].astype(int) - source.rgb[0][inner]).mean() < 4.0


def test_what_a_bag_lacks_is_named(tmp_path: Path, source: Source) -> None:
    lagged = write_real_bag(source, tmp_path / "lag", Layout(depth_lag_ns=30_000_000))
    with pytest.raises(
        GocError, match=r"no camera frame pairs .* 0 pairs within 0.015 s \(replay.slop\)"
    ):
        read(lagged)
    _, steps = read(write_real_bag(source, tmp_path / "ok", Layout()))
    assert steps
    with pytest.raises(GocError, match=r"arm joint\(s\) \['left_panda_joint1'"):
        read(write_real_bag(source, tmp_path / "nojoints", Layout(arm="chain")), PANDA)
    no_base = {"urdf": "panda", "prefix": "{agent}_", "base_frame": "{agent}_pedestal"}
    with pytest.raises(GocError, match=r"'left_pedestal'"):
        read(write_real_bag(source, tmp_path / "urdf", Layout(arm="urdf")), no_base)
    with pytest.raises(GocError, match=r"tool frame 'left_flange' not on /tf"):
        read(tmp_path / "ok", {"source": "tf", "tool_frame": "{agent}_flange"})
    with pytest.raises(ConfigError, match=r"replay\.arms: agent\(s\) \['middle'\]"):
        ReplayWorld(str(tmp_path / "ok"), arms={"middle": PANDA}).reset(TASK, 0)


def test_a_gripper_that_never_closes_is_named(tmp_path: Path, source: Source, caplog: Any) -> None:
    path = write_real_bag(source, tmp_path / "chain", Layout(arm="chain"))
    never = {**CHAIN, "gripper_joints": ["{agent}_finger"], "closed_below": 0.039}
    with caplog.at_level(logging.WARNING, logger="goc_bag.arm_state"):
        read(path, never)
    said = [r.getMessage() for r in caplog.records]
    assert any("'left': the gripper never closed" in m and "left_finger" in m for m in said)


def test_bag_info_says_what_a_replay_reads_and_lacks(bags: dict[str, Path]) -> None:
    from goc_bag.info import describe

    text = describe(bags["joint_states_and_urdf"], "realsense")
    assert "/camera/camera/color/metadata [realsense2_camera_msgs/msg/Metadata] x105" in text
    assert "(not read)" in text and "20.0 Hz" in text
    assert "camera: colour /camera/camera/color/image_raw" in text
    assert "world <- camera_link <- camera_color_frame <- camera_color_optical_frame" in text
    assert "agents: left, right" in text  # from the prefixes of the joint names
    assert "MISSING: " in text and "--arm '{urdf: panda" in text  # URDF joints need the URDF
    ready = describe(bags["joint_states_and_urdf"], "realsense", arm=PANDA)
    assert ready.endswith(
        f"ready, {len(with_tail(read_source(SAMPLE), 10).stamps)} steps (0 dropped)"
    )
    clock = describe(bags["wall_clock_stamps"], "realsense")
    assert "stamps are wall-clock" in clock
    # the project's topic names see the driver's namespace as part of the camera's name
    plain = describe(bags["vendor_types"], "goc")
    assert "camera/camera: colour /camera/camera/color/image_raw" in plain


def test_goc_bag_info_exits_2_naming_a_missing_bag(tmp_path: Path) -> None:
    from test_cli import goc

    res = goc("bag-info", str(tmp_path / "nothing"), cwd=tmp_path)
    assert res.returncode == 2 and "nothing: no such file or directory" in res.stderr
    assert "Traceback" not in res.stderr


def test_depth_without_a_return_is_named(tmp_path: Path, source: Source, caplog: Any) -> None:
    blind = dataclasses.replace(source, depth_mm=[np.zeros_like(d) for d in source.depth_mm])
    path = write_real_bag(blind, tmp_path / "blind", Layout())
    with (
        caplog.at_level(logging.WARNING, logger="goc_bag.reader"),
        pytest.raises(GocError, match=r"blind: at t=0.000 s: .*\(s\) \['camera'\] has no valid"),
    ):
        replay(path, profile="realsense")
    said = [r.getMessage() for r in caplog.records]
    assert any("camera 'camera': the depth frame at stamp 0 has no valid pixel" in m for m in said)

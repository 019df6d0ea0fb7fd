"""Bad bags give one clear error naming what is missing; a bag from another source replays."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from bag_camera import CameraWorld
from goc_bag import messages as msg
from goc_bag.perception import ReplayPerception
from goc_bag.reader import Bag
from goc_bag.samples import sample
from goc_bag.topics import Topics
from goc_bag.world import ReplayWorld
from goc_bag.writer import camera_pose, tool_pose
from rosbags.rosbag2 import StoragePlugin, Writer
from test_bag_replay import AGENTS, TASK, planner, record

from goc_framework import registry
from goc_framework.errors import ConfigError, GocError
from goc_framework.experiments.episode import run_episode
from goc_framework.perception.rgbd import RgbdPerception

K = np.array([[150.0, 0, 48], [0, 150.0, 48], [0, 0, 1]])


def write_bag(path: Path, messages: list[tuple[str, object, int]]) -> Path:
    """A bag of ``(topic, message, stamp)`` written with rosbags directly (another source)."""
    tmp = path.with_suffix(".d")
    with Writer(tmp, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for topic, m, stamp in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, m.__msgtype__, typestore=msg.TYPESTORE)
            w.write(conns[topic], stamp, msg.serialize(m))
    (tmp / f"{tmp.name}.mcap").replace(path)
    return path


def camera_messages(stamp: int = 0, info: bool = True, depth: bool = True, k: np.ndarray = K):
    out = [("/cam/color/image_raw", msg.image(np.zeros((4, 4, 3)), "rgb8", stamp, "opt"), stamp)]
    if depth:
        out.append(
            (
                "/cam/aligned_depth_to_color/image_raw",
                msg.image(np.ones((4, 4)), "32FC1", stamp, "opt"),
                stamp,
            )
        )
    if info:
        out.append(("/cam/color/camera_info", msg.camera_info(k, (4, 4), stamp, "opt"), stamp))
    return out


def joints(stamp: int = 0):
    names = [f"{a}/{x}" for a in AGENTS for x in ("x", "y", "z", "theta", "gripper")]
    return [("/joint_states", msg.joint_state(names, np.zeros(10), np.zeros(10), stamp), stamp)]


def test_path_not_found() -> None:
    with pytest.raises(GocError, match=r"replay.path=/no/such.mcap: no such file"):
        Bag(Path("/no/such.mcap"), Topics(), AGENTS)
    with pytest.raises(ConfigError, match=r"replay\.path"):
        ReplayWorld(None)


def test_truncated_and_corrupt_files(tmp_path: Path) -> None:
    good = tmp_path / "good.mcap"
    record(good, CameraWorld(), RgbdPerception(), max_time=0.3)
    data = good.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(GocError, match=r"cut\.mcap: not a readable ROS 2 bag"):
        Bag(cut, Topics(), AGENTS)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a bag at all")
    with pytest.raises(GocError, match="not a readable ROS 2 bag"):
        Bag(junk, Topics(), AGENTS)


def test_missing_required_topic_lists_the_bags_topics(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "nodepth.mcap", joints() + camera_messages(depth=False))
    with pytest.raises(GocError) as err:
        Bag(path, Topics(), AGENTS)
    text = str(err.value)
    assert "depth image topic /cam/aligned_depth_to_color/image_raw missing" in text
    assert "/cam/color/camera_info [sensor_msgs/msg/CameraInfo]" in text and "/joint_states" in text
    empty = write_bag(tmp_path / "nojoints.mcap", camera_messages())
    with pytest.raises(GocError, match="joint_states or tf"):
        Bag(empty, Topics(), AGENTS)


def test_camera_without_intrinsics(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "noinfo.mcap", joints() + camera_messages(info=False))
    with pytest.raises(
        GocError,
        match=r"camera 'cam' has no intrinsics: CameraInfo topic /cam/color/camera_info missing",
    ):
        Bag(path, Topics(), AGENTS)
    zero = write_bag(tmp_path / "zerok.mcap", joints() + camera_messages(k=np.zeros((3, 3))))
    with pytest.raises(
        GocError, match=r"camera 'cam' has no intrinsics: K on /cam/color/camera_info is \[0.0"
    ):
        Bag(zero, Topics(), AGENTS)
    nan = write_bag(tmp_path / "nank.mcap", joints() + camera_messages(k=np.full((3, 3), np.nan)))
    with pytest.raises(
        GocError, match=r"camera 'cam' has no intrinsics: K on /cam/color/camera_info is \[nan"
    ):
        Bag(nan, Topics(), AGENTS)


def test_camera_without_pose(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "nopose.mcap", joints() + camera_messages())
    with pytest.raises(
        GocError, match=r"camera 'cam' has no pose: no chain of tf_static .* frame 'opt'"
    ):
        Bag(path, Topics(), AGENTS)


def test_bag_of_another_task_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "kin.mcap"
    record(
        path,
        registry.create("env", "kinematic"),
        registry.create("perception", "ground_truth"),
        max_time=0.1,
    )
    other = TASK.__class__.__new__(TASK.__class__)
    other.__dict__.update(TASK.__dict__, name="pick_and_pour")
    with pytest.raises(
        GocError, match=r"recorded for task 'block_stacking'.*run with task=block_stacking"
    ):
        ReplayWorld(str(path)).reset(other, 0)


def foreign_copy(src: Path, dst: Path) -> Path:
    """Our bag as another system would record it: other topic names, no metadata, no
    world time, 16UC1 depth, configurations only as tool frames, the camera two static
    transforms below the world frame."""
    bag = Bag(src, Topics(), AGENTS)
    out, base = [], np.hstack([np.eye(3), [[0.0], [0.0], [0.5]]])
    for i, step in enumerate(bag.steps()):
        s = step.stamp
        cam = step.frames["cameras"]["top"]
        if i == 0:
            in_base = camera_pose(cam["extrinsic"])
            in_base[:, 3] -= base[:, 3]
            tfs = [
                msg.transform("map", "base", base, s),
                msg.transform("base", "rs_optical", in_base, s),
            ]
            out.append(("/tf_static", msg.tf_message(tfs), s))
        out.append(("/rs/color", msg.image(cam["rgb"], "rgb8", s, "rs_optical"), s))
        out.append(("/rs/depth", msg.depth_image(cam["depth"], "16UC1", s, "rs_optical"), s))
        out.append(("/rs/seg", msg.image(cam["segmentation"], "32SC1", s, "rs_optical"), s))
        out.append(
            ("/rs/info", msg.camera_info(cam["intrinsic"], cam["depth"].shape, s, "rs_optical"), s)
        )
        tools = [
            msg.transform("map", f"{a}_tcp", tool_pose(step.q[j]), s) for j, a in enumerate(AGENTS)
        ]
        out.append(("/tf", msg.tf_message(tools), s))
        grip = [f"{a}/gripper" for a in AGENTS]
        out.append(
            ("/arm/joints", msg.joint_state(grip, step.closed.astype(float), np.zeros(2), s), s)
        )
    bag.close()
    return write_bag(dst, out)


FOREIGN = {
    "color": "/{camera}/color",
    "depth": "/{camera}/depth",
    "segmentation": "/{camera}/seg",
    "camera_info": "/{camera}/info",
    "joint_states": "/arm/joints",
    "world_frame": "map",
    "tool_frame": "{agent}_tcp",
}


@pytest.mark.slow
def test_a_bag_from_another_source_replays(tmp_path: Path) -> None:
    ours = tmp_path / "ours.mcap"
    live, seen, _ = record(ours, CameraWorld(), RgbdPerception())
    foreign = foreign_copy(ours, tmp_path / "foreign.mcap")
    with pytest.raises(GocError, match="names no task"):
        ReplayWorld(str(foreign), topics=FOREIGN).reset(TASK, 0)
    world = ReplayWorld(str(foreign), topics=FOREIGN, task=TASK.name)
    perception = ReplayPerception("rgbd")
    with pytest.raises(GocError, match="no segmentation id for object"):
        run_episode(world, perception, planner(), TASK, 0, 60.0)  # no metadata: ids unknown
    # the objects' ids are scene knowledge a real system has too: give them
    ids = {
        n: {"id": o["id"], "half": list(o["half"])} for n, o in seen[0].frames["objects"].items()
    }
    world = ReplayWorld(str(foreign), topics=FOREIGN, task=TASK.name, objects=ids)
    rep = run_episode(world, ReplayPerception("rgbd"), planner(), TASK, 0, 60.0)
    assert rep.metrics["planner_status"] == "done"
    # without true keypoints the verdict is the graph completed on the estimates
    assert rep.metrics["world"]["judged_on"] == "graph"
    # tool frames instead of joints: q is exact up to the quaternion's round-off, qd is a
    # finite difference; the node sequence is the live run's
    nodes = [e["node"] for r in rep.records for e in r.events if e["type"] == "progress"]
    assert nodes == [e["node"] for r in live.records for e in r.events if e["type"] == "progress"]


def test_a_replay_refuses_every_disturbance_before_the_episode() -> None:
    from goc_framework.errors import ConfigError
    from goc_framework.experiments.episode import Disturbance
    from goc_framework.experiments.run import check_world_disturbances

    world = ReplayWorld(path=sample("block_stacking.mcap"))
    check_world_disturbances(world, [Disturbance(kind="none")], ["disturbance"])
    with pytest.raises(ConfigError, match=r"disturbance\.kind='knock_out'.*'replay'"):
        check_world_disturbances(
            world, [Disturbance(kind="knock_out", at_time=1.0)], ["disturbance"]
        )


@pytest.mark.parametrize("task", ["/etc/passwd", "../tasks/evil.yaml", "a/b", ""])
def test_a_bags_metadata_cannot_name_a_file_as_its_task(tmp_path: Path, task: str) -> None:
    from goc_bag import messages as msg
    from goc_bag.metadata import recorded

    meta = msg.string(json.dumps({"task": task, "seed": 1}))
    path = write_bag(tmp_path / "meta.mcap", [*joints(), ("/goc/scene", meta, 0)])
    # the configuration takes a shipped task's name from a bag, never a path: it falls back
    assert recorded("task", str(path), "/goc/scene", None, "block_stacking") == "block_stacking"
    assert recorded("seed", str(path), "/goc/scene", None, 0) == 1
    assert recorded("task", str(path), "/goc/scene", "mine.yaml", "x") == "mine.yaml"  # given


@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_a_replay_path_that_is_no_regular_file_is_refused_by_name(
    tmp_path: Path, kind: str
) -> None:
    path = tmp_path / "run.mcap"
    if kind == "fifo":
        os.mkfifo(path)  # opening it would block: it must never be opened
    else:
        path.symlink_to("/dev/zero")
    with pytest.raises(GocError, match=r"run\.mcap: not a regular file or a rosbag2 directory"):
        Bag(path, Topics(), AGENTS)

"""What ``goc record`` leaves on disk: rosbag2 directories, JPEG colour, arms as a robot's.

Every recording here is read back with rosbags alone (``Reader``, ``AnyReader``), never with
the project's reader, and the arms' tf chain is checked against yourdfpy's forward
kinematics of the Panda URDF.
"""

from __future__ import annotations

import importlib.util
import itertools
import re
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from bag_camera import CameraWorld
from goc_bag import messages as msg
from goc_bag.decisions import decisions
from goc_bag.writer import BagRecorder
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader

from goc_framework import registry
from goc_framework.errors import ConfigError
from goc_framework.experiments.episode import run_episode
from goc_framework.interfaces.world import Command, Observation, World
from goc_framework.model.task_file import load_task
from goc_framework.perception.sources import GroundTruth

TASK = load_task("block_stacking")
AGENTS = [a.name for a in TASK.agents]
PANDA_JOINTS = [f"panda_joint{i}" for i in range(1, 8)] + [
    "panda_finger_joint1",
    "panda_finger_joint2",
]
HOME = np.array([0.0, -0.58, 0.0, -2.4, 0.0, 2.0, 0.785])
"""A Panda arm configuration inside its limits [rad]."""


def hold(obs: Observation) -> Command:
    """A command that keeps every agent where it is."""
    q = np.asarray(obs.q, float)
    return Command(0.1, np.repeat(q[None], 3, 0), np.zeros((3, *q.shape)), obs.gripper_closed)


def drive(
    world: World,
    rec: BagRecorder,
    steps: int,
    before: Callable[[Observation], None] | None = None,
) -> list[Observation]:
    """Record ``steps`` observations of ``world`` held still; ``before`` sees each first."""
    seen = []
    obs = world.reset(TASK, 0)
    for _ in range(steps):
        if before is not None:
            before(obs)
        rec.observe(world, obs)
        seen.append(obs)
        obs = world.step(hold(obs))
    return seen


def read_all(path: Path) -> dict[str, list[Any]]:
    """Topic -> its deserialised messages, read by rosbags' AnyReader."""
    out: dict[str, list[Any]] = {}
    with AnyReader([path], default_typestore=msg.TYPESTORE) as reader:
        for conn, _, raw in reader.messages():
            out.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return out


def embedded_metadata(mcap: Path) -> dict[str, Any]:
    """The rosbag2 metadata rosbags embeds in an MCAP file (record ``serialized_metadata``)."""
    data = mcap.read_bytes()
    at = data.index(b"serialized_metadata") + len(b"serialized_metadata")
    (size,) = struct.unpack_from("<I", data, at)
    return yaml.safe_load(data[at + 4 : at + 4 + size].decode())


def planner():
    return registry.create(
        "planner",
        "goc_mpc",
        waypoint_solver=registry.create("waypoint", "sqp"),
        timing_solver=registry.create("timing", "varpro"),
        horizon_solver=registry.create("horizon", "piqp"),
    )


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    """A short kinematic episode with a camera, recorded into the default layout."""
    out = tmp_path_factory.mktemp("layout")
    rec = BagRecorder(out / "run", AGENTS, {"task": TASK.name, "seed": 0})
    result = run_episode(
        CameraWorld(), GroundTruth(), planner(), TASK, 0, 2.0, on_observation=rec.observe
    )
    return out, rec.close(result.records), result


def test_a_recording_is_a_rosbag2_directory_rosbags_opens(episode) -> None:
    out, stats, result = episode
    bag = out / "run"
    assert sorted(p.name for p in out.iterdir()) == ["run"]  # no staging left beside it
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run.mcap"]
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["relative_file_paths"] == ["run.mcap"] and info["files"][0]["path"] == "run.mcap"
    embedded = embedded_metadata(bag / "run.mcap")
    assert embedded["relative_file_paths"] == ["run.mcap"]
    assert stats["path"] == str(bag) and stats["layout"] == "rosbag2"
    assert stats["bytes"] == sum(p.stat().st_size for p in bag.iterdir())
    steps = stats["steps"]
    assert decisions(result.records)  # the planner decided something: /goc/decisions exists
    assert steps == result.metrics["cycles"] + 1 and stats["frames"] == steps
    expected = {
        "/goc/scene": 1,
        "/tf_static": 1,
        "/goc/decisions": len(decisions(result.records)),
        **dict.fromkeys(["/joint_states", "/tf", "/goc/keypoints", "/goc/world_time"], steps),
    }
    for kind in ("color", "aligned_depth_to_color", "segmentation"):
        expected[f"/top/{kind}/image_raw"] = steps
    expected["/top/color/camera_info"] = steps
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == expected and reader.message_count == sum(expected.values())
    read = read_all(bag)
    assert {t: len(m) for t, m in read.items()} == expected
    names = read["/joint_states"][0].name
    assert list(names) == [f"{a}/{x}" for a in AGENTS for x in ("x", "y", "z", "theta", "gripper")]


def test_a_bare_mcap_path_gets_a_file_that_names_itself(tmp_path: Path) -> None:
    rec = BagRecorder(tmp_path / "kin.mcap", AGENTS, {"task": TASK.name, "seed": 0})
    drive(registry.create("env", "kinematic"), rec, 2)
    stats = rec.close()
    path = tmp_path / "kin.mcap"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kin.mcap"] and path.is_file()
    assert stats["layout"] == "mcap" and stats["bytes"] == path.stat().st_size
    assert embedded_metadata(path)["relative_file_paths"] == ["kin.mcap"]
    assert len(read_all(path)["/joint_states"]) == 2


def test_an_aborted_or_refused_recording_leaves_nothing(tmp_path: Path) -> None:
    rec = BagRecorder(tmp_path / "run", AGENTS, {"task": TASK.name, "seed": 0})
    drive(registry.create("env", "kinematic"), rec, 2)
    assert [p.name for p in tmp_path.iterdir()] != []  # the staging directory, hidden
    assert not (tmp_path / "run").exists()
    rec.abort()
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "run").mkdir()
    with pytest.raises(ConfigError, match=re.escape(f"record.path={tmp_path / 'run'} exists")):
        BagRecorder(tmp_path / "run", AGENTS, {})
    with pytest.raises(ConfigError, match=r"record\.color_format='png'; valid: raw, jpeg"):
        BagRecorder(tmp_path / "other", AGENTS, {}, color_format="png")
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


def test_jpeg_colour_is_what_the_live_run_saw(tmp_path: Path) -> None:
    cv2 = pytest.importorskip("cv2")
    originals: list[np.ndarray] = []
    rec = BagRecorder(tmp_path / "run", AGENTS, {"task": TASK.name}, color_format="jpeg")
    seen = drive(
        CameraWorld(),
        rec,
        3,
        before=lambda obs: originals.append(obs.frames["cameras"]["top"]["rgb"].copy()),
    )
    rec.close()
    read = read_all(tmp_path / "run")
    assert "/top/color/image_raw" not in read
    jpegs = read["/top/color/image_raw/compressed"]
    assert len(jpegs) == 3
    for jpeg, obs, original in zip(jpegs, seen, originals, strict=True):
        assert jpeg.__msgtype__ == "sensor_msgs/msg/CompressedImage"
        assert jpeg.format == "rgb8; jpeg compressed bgr8"
        assert jpeg.header.frame_id == "top_color_optical_frame"
        decoded = cv2.imdecode(np.asarray(jpeg.data, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
        live = obs.frames["cameras"]["top"]["rgb"]
        assert np.array_equal(decoded, live)  # the live run perceived the bag's pixels
        assert np.abs(live.astype(int) - original).mean() < 3.0  # quality 95


# --- arms -----------------------------------------------------------------------------


def panda_urdf() -> Path:
    spec = importlib.util.find_spec("mani_skill")
    if spec is None or not spec.submodule_search_locations:
        pytest.skip("the Panda URDF ships with ManiSkill, which is not installed")
    root = Path(next(iter(spec.submodule_search_locations)))
    return root / "assets" / "robots" / "panda" / "panda_v2.urdf"


def yaw_pose(yaw: float, t: tuple[float, float, float]) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0, t[0]], [s, c, 0, t[1]], [0, 0, 1, t[2]]], float)


BASES = {"left": yaw_pose(np.pi / 2, (0.0, -0.6, 0.0)), "right": yaw_pose(-np.pi / 2, (0, 0.6, 0))}


class ArmWorld(World):
    """The kinematic world whose frames carry Panda joint states (as ManiSkill's do).

    Args:
        velocities: Give the joints' velocities too.
    """

    name = "kinematic_arms"

    def __init__(self, velocities: bool = True) -> None:
        self.world = registry.create("env", "kinematic")
        self.control_dt = self.world.control_dt
        self.urdf, self.velocities, self.k = str(panda_urdf()), velocities, 0

    def joints(self, j: int) -> list[float]:
        arm = HOME + 0.3 * np.sin(0.7 * self.k + np.arange(7) + j)
        return [*arm.tolist(), 0.03, 0.03]

    def _frames(self, obs: Observation) -> Observation:
        robots = {}
        for j, agent in enumerate(AGENTS):
            entry = {
                "urdf": self.urdf,
                "base": BASES[agent],
                "joints": dict(zip(PANDA_JOINTS, self.joints(j), strict=True)),
                "tool_link": "panda_hand_tcp",
            }
            if self.velocities:
                entry["velocities"] = dict.fromkeys(PANDA_JOINTS, 0.1 * (j + 1))
            robots[agent] = entry
        obs.frames = {**obs.frames, "robots": robots}
        self.k += 1
        return obs

    def reset(self, task: Any, seed: int) -> Observation:
        self.k = 0
        return self._frames(self.world.reset(task, seed))

    def step(self, command: Command) -> Observation:
        return self._frames(self.world.step(command))

    def evaluate(self):
        return self.world.evaluate()

    def disturb(self, kind: str, **params: Any) -> dict[str, Any]:
        return self.world.disturb(kind, **params)

    @property
    def margins(self) -> dict[str, float]:
        return self.world.margins


def chain_to_world(transforms: list[Any], frame: str) -> np.ndarray:
    """``(4, 4)`` pose of ``frame`` in ``world``: the product of tf's transforms up to it."""
    from scipy.spatial.transform import Rotation

    parents = {t.child_frame_id: t for t in transforms}
    pose = np.eye(4)
    while frame != "world":
        t = parents[frame]
        r, p = t.transform.rotation, t.transform.translation
        local = np.eye(4)
        local[:3, :3] = Rotation.from_quat([r.x, r.y, r.z, r.w]).as_matrix()  # scalar last
        local[:3, 3] = [p.x, p.y, p.z]
        pose = local @ pose
        frame = t.header.frame_id
    return pose


def test_realsense_arms_are_prefixed_joints_and_a_tf_chain_to_the_tcp(tmp_path: Path) -> None:
    yourdfpy = pytest.importorskip("yourdfpy")
    world = ArmWorld()
    rec = BagRecorder(tmp_path / "run", AGENTS, {"task": TASK.name}, profile="realsense")
    seen = drive(world, rec, 4)
    rec.close()
    read = read_all(tmp_path / "run")
    assert set(read) == {"/joint_states", "/tf", "/tf_static"}  # no cameras in this world
    names = [f"{a}_{j}" for a in AGENTS for j in PANDA_JOINTS]
    oracle = yourdfpy.URDF.load(
        world.urdf,
        load_meshes=False,
        build_collision_scene_graph=False,
        load_collision_meshes=False,
    )
    (static,) = read["/tf_static"]
    links = [f"panda_link{i}" for i in range(8)]
    fixed = {("world", f"{a}_panda_link0") for a in AGENTS}
    fixed |= {
        (f"{a}_{p}", f"{a}_{c}")
        for a in AGENTS
        for p, c in [
            ("panda_link7", "panda_link8"),
            ("panda_link8", "panda_hand"),
            ("panda_hand", "panda_hand_tcp"),
        ]
    }
    assert {(t.header.frame_id, t.child_frame_id) for t in static.transforms} == fixed
    moving = {(f"{a}_{p}", f"{a}_{c}") for a in AGENTS for p, c in itertools.pairwise(links)}
    for state, tf, obs in zip(read["/joint_states"], read["/tf"], seen, strict=True):
        robots = obs.frames["robots"]
        assert list(state.name) == names
        expected = [v for a in AGENTS for v in robots[a]["joints"].values()]
        assert np.array_equal(state.position, expected)
        assert np.array_equal(state.velocity, np.repeat([0.1, 0.2], len(PANDA_JOINTS)))
        assert {(t.header.frame_id, t.child_frame_id) for t in tf.transforms} == moving
        for agent in AGENTS:
            oracle.update_cfg(robots[agent]["joints"])
            fk = np.vstack([BASES[agent], [0, 0, 0, 1]]) @ oracle.get_transform(
                "panda_hand_tcp", "panda_link0"
            )
            tcp = chain_to_world(static.transforms + tf.transforms, f"{agent}_panda_hand_tcp")
            assert np.allclose(tcp, fk, atol=1e-9)


def test_realsense_arms_without_velocities_and_agents_without_arms(tmp_path: Path) -> None:
    rec = BagRecorder(tmp_path / "arms", AGENTS, {"task": TASK.name}, profile="realsense")
    drive(ArmWorld(velocities=False), rec, 2)
    rec.close()
    (state, _) = read_all(tmp_path / "arms")["/joint_states"]
    assert len(state.name) == 2 * len(PANDA_JOINTS) and len(state.velocity) == 0
    rec = BagRecorder(tmp_path / "kin", AGENTS, {"task": TASK.name}, profile="realsense")
    drive(registry.create("env", "kinematic"), rec, 2)  # no robots in the frames: as today
    rec.close()
    read = read_all(tmp_path / "kin")
    assert read["/joint_states"][0].name[:5] == [
        "left/x",
        "left/y",
        "left/z",
        "left/theta",
        "left/gripper",
    ]
    assert {t.child_frame_id for t in read["/tf"][0].transforms} == {f"{a}/tool" for a in AGENTS}

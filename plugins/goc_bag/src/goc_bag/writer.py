"""Writing a run as a ROS 2 bag (MCAP storage, zstd-compressed chunks) with rosbags.

The recording is a rosbag2 directory (``metadata.yaml`` and the MCAP file it names), or a
bare MCAP file where its path ends in ``.mcap``. It is written into a hidden sibling and
renamed into place by :meth:`BagRecorder.close`, so nothing half-written is ever at its path
(:class:`Staging`); :meth:`BagRecorder.abort` removes it.

One call of :meth:`BagRecorder.observe` per world observation, stamped with the world time
``t`` [s] as ``round(t * 1e9)`` [ns]: per camera the colour (``Image`` rgb8, or a JPEG
``CompressedImage`` on ``.../compressed`` with ``color_format="jpeg"``), depth,
segmentation images and ``CameraInfo``, the agents' configurations on ``joint_states``
(``{agent}/x``, ``/y``, ``/z`` [m], ``/theta`` [rad], ``/gripper`` (1 = closed), positions
and velocities), their tool frames on ``tf``, the true keypoints and the exact world time.
The first call also writes the latched topics: the camera poses on ``tf_static`` and the
scene metadata (JSON). :meth:`BagRecorder.close` adds the run's decisions per cycle.

With ``profile="realsense"`` (:mod:`goc_bag.realsense`) only a real robot's topics are
written, with a RealSense camera's artefacts; the artefacts are put into the observation's
frames too (:meth:`BagRecorder.observe` runs before perception), so the live run perceives
what the bag holds and a replay through the same perception makes its decisions (the same
holds for JPEG colour). Where the observation's frames carry the arms' joint states
(``frames["robots"]``, the ManiSkill world), that profile writes them as a real arm does
(:class:`RobotArms`): the URDF's joints prefixed ``{agent}_`` on ``joint_states`` and the
links from ``world`` to the TCP on ``tf_static`` and ``tf``, as robot_state_publisher does.
"""

from __future__ import annotations

import contextlib
import json
import logging
import shutil
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

from goc_bag import messages as msg
from goc_bag.arms import PANDA_TOOL_LINK, ArmModel, ArmSpec, chain_transforms
from goc_bag.decisions import decisions
from goc_bag.realsense import RealsenseNoise, check_profile
from goc_bag.topics import Topics, optical_frame
from goc_framework.errors import ConfigError, GocError
from goc_framework.interfaces.world import Observation, World

log = logging.getLogger(__name__)

FORMAT = "goc-bag/1"
"""``format`` of the scene metadata."""
AXES = ("x", "y", "z", "theta")
ROBOTS = "robots"
"""The key of ``Observation.frames`` with the arms' joint states (:class:`RobotArms`)."""
COLOR_FORMATS = ("raw", "jpeg")
"""``record.color_format``: ``sensor_msgs/Image`` rgb8, or image_transport's JPEG
``sensor_msgs/CompressedImage`` on ``<color topic>/compressed``."""
JPEG_QUALITY = 95
"""JPEG quality of ``record.color_format=jpeg`` (image_transport's default is 95)."""
FOREVER = QosTime(0, 0)
LATCHED = Qos(
    QosHistory.KEEP_LAST,
    1,
    QosReliability.RELIABLE,
    QosDurability.TRANSIENT_LOCAL,
    FOREVER,
    FOREVER,
    QosLiveliness.AUTOMATIC,
    FOREVER,
    False,
)
"""QoS of latched topics (``tf_static``, scene): late subscribers get the last message."""


def joint_names(agents: Sequence[str]) -> list[str]:
    """``{agent}/x, /y, /z, /theta, /gripper`` for every agent, in order."""
    return [f"{a}/{axis}" for a in agents for axis in (*AXES, "gripper")]


def tool_pose(q: np.ndarray) -> np.ndarray:
    """``[R | t]`` of a tool at ``q = (x, y, z, theta)``: ``R`` = rotation by theta about x.

    The convention for worlds that give no tool orientation (``Observation.tool_rotations``);
    the tool frames of those that do carry theirs.
    """
    c, s = np.cos(q[3]), np.sin(q[3])
    return np.array([[1, 0, 0, q[0]], [0, c, -s, q[1]], [0, s, c, q[2]]], float)


def camera_pose(extrinsic: np.ndarray) -> np.ndarray:
    """The camera's pose in the world ``[R^T | -R^T t]`` from the extrinsic ``[R | t]``."""
    r, t = extrinsic[:, :3], extrinsic[:, 3]
    return np.hstack([r.T, (-r.T @ t)[:, None]])


class BagRecorder:
    """Writes a run into a ROS 2 bag (see the module docstring).

    Args:
        path: The recording to write (must not exist): a rosbag2 directory, or a bare MCAP
            file where it ends in ``.mcap`` (see :class:`Staging`).
        agents: Agent names, in the world's order.
        meta: Scene metadata to store (task, seed, control period, ...).
        topics: Topic names.
        depth_encoding: ``auto``, ``32FC1`` or ``16UC1`` (see :func:`messages.depth_encoding`).
        compression: ``zstd`` (compressed chunks) or ``none``.
        profile: ``goc`` (everything) or ``realsense`` (a real robot's topics only: no
            segmentation, true keypoints, scene metadata, world time or decisions; 16UC1
            depth and colour with :class:`~goc_bag.realsense.RealsenseNoise`'s artefacts;
            arms in ``frames["robots"]`` as joint states and links, :class:`RobotArms`).
        noise: The artefacts of the ``realsense`` profile (default: the class's defaults).
        seed: Seed of the artefacts' draws.
        color_format: ``raw`` (``sensor_msgs/Image`` rgb8) or ``jpeg`` (image_transport's
            ``sensor_msgs/CompressedImage`` on ``<color topic>/compressed``, quality
            :data:`JPEG_QUALITY`; the decoded image replaces the observation's, so the live
            run perceives what the bag holds).

    Attributes:
        arms: The arms written as joint states (set by the first :meth:`observe`).

    Raises:
        ConfigError: ``path`` exists, or a bad encoding, compression, profile or colour
            format.
    """

    def __init__(
        self,
        path: Path,
        agents: Sequence[str],
        meta: dict[str, Any],
        topics: Topics | None = None,
        depth_encoding: str = "auto",
        compression: str = "zstd",
        profile: str = "goc",
        noise: RealsenseNoise | None = None,
        seed: int = 0,
        color_format: str = "raw",
    ) -> None:
        self.profile = check_profile(profile)
        self.noise = noise or RealsenseNoise()
        self.rng = np.random.default_rng(seed)
        if path.exists():
            raise ConfigError(f"record.path={path} exists; remove it or name another path")
        if depth_encoding not in ("auto", "32FC1", "16UC1"):
            raise ConfigError(
                f"record.depth_encoding={depth_encoding!r}; valid: auto, 32FC1, 16UC1"
            )
        if compression not in ("zstd", "none"):
            raise ConfigError(f"record.compression={compression!r}; valid: zstd, none")
        if color_format not in COLOR_FORMATS:
            raise ConfigError(
                f"record.color_format={color_format!r}; valid: {', '.join(COLOR_FORMATS)}"
            )
        self.color_format = color_format
        self.path, self.agents, self.meta = path, list(agents), dict(meta)
        self.topics = topics or Topics()
        self.depth_encoding = "16UC1" if self.real else depth_encoding
        self.staging = Staging(path)
        try:
            self.writer = Writer(self.staging.bag, version=8, storage_plugin=StoragePlugin.MCAP)
            if compression == "zstd":
                self.writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            self.writer.open()
        except BaseException:
            self.staging.discard()
            raise
        self.conns: dict[str, Any] = {}
        self.static: dict[str, np.ndarray] = {}
        self.arms = RobotArms(self.agents, {}, self.topics.world_frame)
        self.steps, self.frames, self.write_s = 0, 0, 0.0

    @property
    def real(self) -> bool:
        """Whether this is a ``realsense`` recording (a real robot's topics only)."""
        return self.profile == "realsense"

    def _write(self, topic: str, message: Any, stamp: int, latched: bool = False) -> None:
        if topic not in self.conns:
            qos = [LATCHED] if latched else []
            self.conns[topic] = self.writer.add_connection(
                topic, message.__msgtype__, typestore=msg.TYPESTORE, offered_qos_profiles=qos
            )
        self.writer.write(self.conns[topic], stamp, msg.serialize(message))

    def observe(self, world: World, obs: Observation) -> None:
        """Write one observation of ``world`` (see the module docstring)."""
        t0 = time.perf_counter()
        stamp = round(float(obs.t) * 1e9)
        cams = (obs.frames or {}).get("cameras", {})
        robots = (obs.frames or {}).get(ROBOTS, {}) if self.real else {}
        if self.steps == 0:
            self.meta |= {"world": world.name, "control_dt": float(world.control_dt)}
            self.meta["margins"] = {k: float(v) for k, v in world.margins.items()}
            self.meta["goal_slack"] = float(getattr(world, "goal_slack", 0.0))
            self.meta["tool_rotations"] = obs.tool_rotations is not None
            self.arms = RobotArms(self.agents, robots, self.topics.world_frame)
            if self.arms.models:
                self.meta["arms"] = self.arms.describe()
            self._write_latched(obs, cams, stamp)
        moved = self._write_cameras(cams, stamp)
        self._write_state(obs, stamp, moved, robots)
        self.steps += 1
        self.frames += len(cams)
        self.write_s += time.perf_counter() - t0

    def _write_latched(self, obs: Observation, cams: dict[str, Any], stamp: int) -> None:
        objects = {
            name: {"id": int(o["id"]), "half": None if o.get("half") is None else list(o["half"])}
            for name, o in (obs.frames or {}).get("objects", {}).items()
        }
        cameras = {
            name: {
                "frame_id": optical_frame(name),
                "extrinsic": np.asarray(c["extrinsic"]).tolist(),
            }
            for name, c in cams.items()
        }
        meta = {"format": FORMAT, **self.meta, "agents": self.agents}
        meta |= {"objects": objects, "cameras": cameras, "keypoints": sorted(obs.keypoints)}
        if not self.real:
            self._write(self.topics.scene, msg.string(json.dumps(meta)), stamp, latched=True)
        world = self.topics.world_frame
        tfs = []
        for name, c in cams.items():
            self.static[name] = np.asarray(c["extrinsic"], float)
            tfs.append(
                msg.transform(world, optical_frame(name), camera_pose(self.static[name]), stamp)
            )
        tfs += self.arms.static(stamp)
        if tfs:
            self._write(self.topics.tf_static, msg.tf_message(tfs), stamp, latched=True)

    def _write_cameras(self, cams: dict[str, Any], stamp: int) -> list[Any]:
        """Write every camera's images; return the poses of cameras that moved (for ``tf``)."""
        moved = []
        for name, c in sorted(cams.items()):
            frame = optical_frame(name)
            depth, rgb = np.asarray(c["depth"], float), c["rgb"]
            if self.real:  # the live run perceives what the camera gave, as a robot does
                depth, rgb = self.noise.depth(depth, self.rng), self.noise.rgb(rgb, self.rng)
                c["depth"], c["rgb"] = depth, rgb
            enc = msg.depth_encoding(depth, self.depth_encoding)
            c["rgb"] = self._write_color(self.topics.camera("color", name), rgb, stamp, frame)
            self._write(
                self.topics.camera("depth", name), msg.depth_image(depth, enc, stamp, frame), stamp
            )
            if c.get("segmentation") is not None and not self.real:
                seg = msg.image(c["segmentation"], "32SC1", stamp, frame)
                self._write(self.topics.camera("segmentation", name), seg, stamp)
            info = msg.camera_info(c["intrinsic"], depth.shape, stamp, frame)
            self._write(self.topics.camera("camera_info", name), info, stamp)
            extrinsic = np.asarray(c["extrinsic"], float)
            if name in self.static and not np.array_equal(extrinsic, self.static[name]):
                moved.append(
                    msg.transform(self.topics.world_frame, frame, camera_pose(extrinsic), stamp)
                )
        return moved

    def _write_color(self, topic: str, rgb: np.ndarray, stamp: int, frame: str) -> np.ndarray:
        """Write a colour image as :attr:`color_format` says; return the pixels the bag holds.

        Args:
            topic: The camera's colour topic (``jpeg``: ``/compressed`` is appended).
            rgb: ``(H, W, 3)`` uint8 RGB.
            stamp: Stamp [ns].
            frame: Optical frame id.

        Returns:
            ``rgb`` itself (``raw``), or the JPEG decoded as image_transport decodes it.
        """
        if self.color_format == "raw":
            self._write(topic, msg.image(rgb, "rgb8", stamp, frame), stamp)
            return rgb
        from goc_bag import images  # OpenCV: needed for jpeg only

        pixels = np.asarray(rgb, np.uint8)
        jpeg = images.compressed_color(pixels, stamp, frame, "jpeg", JPEG_QUALITY)
        self._write(f"{topic}/compressed", jpeg, stamp)
        return images.color(jpeg)

    def _write_state(
        self, obs: Observation, stamp: int, moved: list[Any], robots: Mapping[str, Any]
    ) -> None:
        q = np.asarray(obs.q, float)
        if len(q) != len(self.agents):
            raise GocError(f"observation has {len(q)} agents, the recording {len(self.agents)}")
        names, pos, vel = joint_state(self.agents, self.arms, obs, robots)
        self._write(self.topics.joint_states, msg.joint_state(names, pos, vel, stamp), stamp)
        world = self.topics.world_frame
        rot = obs.tool_rotations
        tools = [
            msg.transform(
                world,
                self.topics.tool(a),
                tool_pose(q[j]) if rot is None else np.hstack([rot[j], q[j, :3, None]]),
                stamp,
            )
            for j, a in enumerate(self.agents)
            if a not in self.arms.models
        ]
        tools += self.arms.moving(robots, stamp)
        self._write(self.topics.tf, msg.tf_message(tools + moved), stamp)
        if not self.real:  # a real robot knows neither the true keypoints nor a world time
            self._write_truth(obs, stamp)

    def _write_truth(self, obs: Observation, stamp: int) -> None:
        """The true keypoints on ``keypoints`` and the exact world time [s]."""
        world = self.topics.world_frame
        if obs.keypoints:
            points = [
                msg.transform(
                    world, k, np.hstack([np.eye(3), np.asarray(p, float)[:, None]]), stamp
                )
                for k, p in sorted(obs.keypoints.items())
            ]
            self._write(self.topics.keypoints, msg.tf_message(points), stamp)
        self._write(self.topics.world_time, msg.float64(obs.t), stamp)

    def close(self, records: Sequence[Any] = ()) -> dict[str, Any]:
        """Write the decisions of ``records`` (per cycle), finish the bag, move it to ``path``.

        Nothing appears at ``path`` unless the whole bag was written (see :class:`Staging`).

        Returns:
            ``{path, layout, bytes, steps, frames, bytes_per_frame, bytes_per_step,
            write_s_per_step}``: ``layout`` is ``rosbag2`` (a directory) or ``mcap`` (a
            bare file), ``bytes`` the recording's total size [B], ``write_s_per_step`` [s].

        Raises:
            GocError: ``path`` appeared while recording (the bag is left where it was
                written, named in the message).
        """
        try:
            for row in [] if self.real else decisions(records):
                stamp = round(row["t"] * 1e9)
                self._write(self.topics.decisions, msg.string(json.dumps(row)), stamp)
            self.writer.close()
        except BaseException:
            self.abort()
            raise
        self.staging.commit()
        size = self.staging.size()
        return {
            "path": str(self.path),
            "layout": "mcap" if self.staging.bare else "rosbag2",
            "bytes": size,
            "steps": self.steps,
            "frames": self.frames,
            "bytes_per_frame": size / self.frames if self.frames else None,
            "bytes_per_step": size / self.steps if self.steps else None,
            "write_s_per_step": self.write_s / self.steps if self.steps else 0.0,
        }

    def abort(self) -> None:
        """Drop a half-written bag: nothing is left at ``path`` or beside it."""
        with contextlib.suppress(Exception):
            self.writer.abort()
        self.staging.discard()


class RobotArms:
    """The arms of ``frames["robots"]`` as a real robot publishes them (``realsense``).

    An observation's ``frames["robots"]`` maps an agent to ``{"urdf": path, "base": (3, 4)
    [R | t] of the base link in the world [m], "joints": {URDF joint: position [rad or m]},
    "velocities": {URDF joint: velocity} (optional), "tool_link": URDF link of the TCP}``
    (the ManiSkill world gives it). Each such agent's names get the prefix ``{agent}_``
    (multi-arm cells prefix their xacros so that names do not collide): its joints go on
    ``/joint_states`` (:meth:`joints`) and its links on ``tf`` as robot_state_publisher
    publishes them, ``world -> {agent}_{base link}`` and the fixed joints' transforms once on
    ``tf_static`` (:meth:`static`), the moving joints' every step on ``tf`` (:meth:`moving`).

    Args:
        agents: The recording's agents, in order.
        robots: The first observation's ``frames["robots"]`` (empty: no arms).
        world_frame: The root frame of the base poses.

    Raises:
        ConfigError: An entry's URDF or tool link cannot be used (see
            :meth:`~goc_bag.arms.ArmSpec.from_config`).
        GocError: An entry lacks a key or a joint of its chain.
    """

    def __init__(self, agents: Sequence[str], robots: Mapping[str, Any], world_frame: str) -> None:
        self.world_frame = world_frame
        self.models: dict[str, ArmModel] = {
            a: arm_model(a, robots[a]) for a in agents if a in robots
        }
        self.first = {a: robots[a] for a in self.models}
        self.bases = {a: base_pose(a, robots[a]) for a in self.models}
        self.fixed = {a: [j.kind == "fixed" for j in m.chain] for a, m in self.models.items()}

    def describe(self) -> dict[str, dict[str, str]]:
        """Per arm ``{urdf, prefix, tool_link}`` (for :func:`goc_bag.record.replay_overrides`)."""
        return {
            a: {"urdf": str(m.spec.urdf), "prefix": m.spec.prefix, "tool_link": m.spec.tool_link}
            for a, m in self.models.items()
        }

    def _entry(self, agent: str, robots: Mapping[str, Any]) -> Mapping[str, Any]:
        if agent not in robots:
            raise GocError(
                f"frames['robots'] lacks agent {agent!r}, which the recording started with; "
                f"present: {sorted(robots)}"
            )
        return robots[agent]

    def _positions(self, agent: str, entry: Mapping[str, Any]) -> dict[str, float]:
        """Bag joint name -> position of an entry's ``joints``."""
        spec = self.models[agent].spec
        return {spec.bag_joint(n): float(v) for n, v in _field(agent, entry, "joints").items()}

    def joints(
        self, agent: str, robots: Mapping[str, Any]
    ) -> tuple[list[str], list[float], list[float] | None]:
        """``agent``'s prefixed joint names, positions [rad or m] and velocities (or None).

        Velocities are None unless the entry gives one for every joint.
        """
        entry = self._entry(agent, robots)
        positions = self._positions(agent, entry)
        spec = self.models[agent].spec
        given = {
            spec.bag_joint(n): float(v) for n, v in dict(entry.get("velocities") or {}).items()
        }
        names = list(positions)
        vel = [given[n] for n in names] if set(names) <= set(given) else None
        return names, list(positions.values()), vel

    def static(self, stamp: int) -> list[Any]:
        """``tf_static``: ``world -> base`` and every fixed joint's transform of each arm."""
        out = []
        for agent, model in self.models.items():
            base = self.bases[agent]
            out.append(msg.transform(self.world_frame, _base_frame(model), base, stamp))
            chain = chain_transforms(model, self._positions(agent, self.first[agent]))
            out += [
                msg.transform(parent, child, pose, stamp)
                for (parent, child, pose), fixed in zip(chain, self.fixed[agent], strict=True)
                if fixed
            ]
        return out

    def moving(self, robots: Mapping[str, Any], stamp: int) -> list[Any]:
        """``tf``: every moving joint's transform of each arm (its base too where it moved)."""
        out = []
        for agent, model in self.models.items():
            entry = self._entry(agent, robots)
            base = base_pose(agent, entry)
            if not np.array_equal(base, self.bases[agent]):
                out.append(msg.transform(self.world_frame, _base_frame(model), base, stamp))
            chain = chain_transforms(model, self._positions(agent, entry))
            out += [
                msg.transform(parent, child, pose, stamp)
                for (parent, child, pose), fixed in zip(chain, self.fixed[agent], strict=True)
                if not fixed
            ]
        return out


def _field(agent: str, entry: Mapping[str, Any], key: str) -> Any:
    """``entry[key]`` of ``frames["robots"][agent]``, or a GocError naming both."""
    if key not in entry:
        raise GocError(
            f"frames['robots'][{agent!r}] has no {key!r}; it has {sorted(entry)} "
            "(needs urdf, base, joints)"
        )
    return entry[key]


def arm_model(agent: str, entry: Mapping[str, Any]) -> ArmModel:
    """The :class:`~goc_bag.arms.ArmModel` of a ``frames["robots"]`` entry.

    Its joint and link names get the prefix ``{agent}_``; its tool link is the entry's
    ``tool_link`` (default ``panda_hand_tcp``).
    """
    data = {
        "urdf": str(_field(agent, entry, "urdf")),
        "prefix": f"{agent}_",
        "tool_link": str(entry.get("tool_link") or PANDA_TOOL_LINK),
    }
    return ArmModel(ArmSpec.from_config(agent, data))


def _base_frame(model: ArmModel) -> str:
    """The ``tf`` frame of an arm's base link (set with its URDF, which every arm has here)."""
    frame = model.spec.base_frame
    assert frame is not None  # ArmSpec.from_config names it when a URDF is given
    return frame


def base_pose(agent: str, entry: Mapping[str, Any]) -> np.ndarray:
    """``(3, 4)`` ``[R | t]`` of an entry's base link in the world [m].

    Raises:
        GocError: The entry has no ``base`` or it is not ``(3, 4)`` or ``(4, 4)``.
    """
    base = np.asarray(_field(agent, entry, "base"), float)
    if base.shape not in ((3, 4), (4, 4)):
        raise GocError(f"frames['robots'][{agent!r}]['base'] is {base.shape}, not (3, 4)")
    return base[:3]


class Staging:
    """Where a recording is written until it is whole: a hidden sibling of its path.

    A ``path`` ending in ``.mcap`` is a bare MCAP file; any other is a rosbag2 directory
    (``metadata.yaml`` and the MCAP file it names). rosbags' writer names its MCAP file after
    its directory (``{dir}/{dir.name}.mcap``), so the bag is written into
    ``{parent}/.{name}.XXXX.partial/{stem}/`` (``stem``: ``name`` less ``.mcap``): the file
    name, ``metadata.yaml`` and the rosbag2 metadata embedded in the MCAP file are final
    from the start, and :meth:`commit` only renames (atomic within one file system).

    Args:
        path: The recording's final path (must not exist).
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.bare = path.suffix == ".mcap"
        path.parent.mkdir(parents=True, exist_ok=True)
        self.root = Path(
            tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
        )
        self.bag = self.root / (path.stem if self.bare else path.name)
        """The rosbag2 directory to write (it must not exist yet: rosbags creates it)."""

    @property
    def mcap(self) -> Path:
        """The MCAP file rosbags writes into :attr:`bag`."""
        return self.bag / f"{self.bag.name}.mcap"

    def commit(self) -> None:
        """Move the finished bag to :attr:`path` (the directory, or the bare MCAP file).

        Raises:
            GocError: :attr:`path` appeared meanwhile (the bag stays in :attr:`bag`).
        """
        if self.path.exists():
            raise GocError(
                f"record.path={self.path} appeared while recording; the recording is in {self.bag}"
            )
        (self.mcap if self.bare else self.bag).rename(self.path)
        shutil.rmtree(self.root, ignore_errors=True)

    def discard(self) -> None:
        """Remove the staging directory and whatever was written into it."""
        shutil.rmtree(self.root, ignore_errors=True)

    def size(self) -> int:
        """Bytes of the committed recording: the file, or every file of the directory."""
        if self.path.is_file():
            return self.path.stat().st_size
        return sum(p.stat().st_size for p in self.path.rglob("*") if p.is_file())


def joint_state(
    agents: Sequence[str], arms: RobotArms, obs: Observation, robots: Mapping[str, Any]
) -> tuple[list[str], np.ndarray, np.ndarray]:
    """``/joint_states``' names, positions and velocities (empty when any is unknown).

    An arm of ``arms`` gives its URDF joints (:meth:`RobotArms.joints`); any other agent
    ``{agent}/x, /y, /z`` [m], ``/theta`` [rad] and ``/gripper`` (1 = closed).
    """
    q, qd = np.asarray(obs.q, float), np.asarray(obs.qd, float)
    closed = np.asarray(obs.gripper_closed, bool)
    names: list[str] = []
    pos: list[float] = []
    vel: list[float] | None = []
    for j, agent in enumerate(agents):
        if agent in arms.models:
            n, p, v = arms.joints(agent, robots)
        else:
            n, p, v = joint_names([agent]), [*q[j], float(closed[j])], [*qd[j], 0.0]
        names += n
        pos += p
        vel = None if vel is None or v is None else vel + v
    return names, np.asarray(pos, float), np.asarray(vel or [], float)

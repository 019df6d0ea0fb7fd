"""Writing a run as a ROS 2 bag (MCAP storage, zstd-compressed chunks) with rosbags.

One call of :meth:`BagRecorder.observe` per world observation, stamped with the world time
``t`` [s] as ``round(t * 1e9)`` [ns]: per camera the colour, depth, segmentation images and
``CameraInfo``, the agents' configurations on ``joint_states`` (``{agent}/x``, ``/y``,
``/z`` [m], ``/theta`` [rad], ``/gripper`` (1 = closed), positions and velocities), their
tool frames on ``tf``, the true keypoints and the exact world time. The first call also
writes the latched topics: the camera poses on ``tf_static`` and the scene metadata (JSON).
:meth:`BagRecorder.close` adds the run's decisions per cycle and moves the MCAP file to
its path. With ``profile="realsense"`` (:mod:`goc_bag.realsense`) only a real robot's
topics are written, with a RealSense camera's artefacts; the artefacts are put into the
observation's frames too (:meth:`BagRecorder.observe` runs before perception), so the live
run perceives what the bag holds and a replay through the same perception makes its
decisions.
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from collections.abc import Sequence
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
from goc_bag.decisions import decisions
from goc_bag.realsense import RealsenseNoise, check_profile
from goc_bag.topics import Topics, optical_frame
from goc_framework.errors import ConfigError, GocError
from goc_framework.interfaces.world import Observation, World

log = logging.getLogger(__name__)

FORMAT = "goc-bag/1"
"""``format`` of the scene metadata."""
AXES = ("x", "y", "z", "theta")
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
        path: The ``.mcap`` file to write (must not exist).
        agents: Agent names, in the world's order.
        meta: Scene metadata to store (task, seed, control period, ...).
        topics: Topic names.
        depth_encoding: ``auto``, ``32FC1`` or ``16UC1`` (see :func:`messages.depth_encoding`).
        compression: ``zstd`` (compressed chunks) or ``none``.
        profile: ``goc`` (everything) or ``realsense`` (a real robot's topics only: no
            segmentation, true keypoints, scene metadata, world time or decisions; 16UC1
            depth and colour with :class:`~goc_bag.realsense.RealsenseNoise`'s artefacts).
        noise: The artefacts of the ``realsense`` profile (default: the class's defaults).
        seed: Seed of the artefacts' draws.

    Raises:
        ConfigError: ``path`` exists, or a bad encoding, compression or profile.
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
    ) -> None:
        self.profile = check_profile(profile)
        self.noise = noise or RealsenseNoise()
        self.rng = np.random.default_rng(seed)
        if path.exists():
            raise ConfigError(f"record.path={path} exists; remove it or name another file")
        if depth_encoding not in ("auto", "32FC1", "16UC1"):
            raise ConfigError(
                f"record.depth_encoding={depth_encoding!r}; valid: auto, 32FC1, 16UC1"
            )
        if compression not in ("zstd", "none"):
            raise ConfigError(f"record.compression={compression!r}; valid: zstd, none")
        self.path, self.agents, self.meta = path, list(agents), dict(meta)
        self.topics = topics or Topics()
        self.depth_encoding = "16UC1" if self.real else depth_encoding
        path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = path.with_name(f".{path.stem}.rosbag2")
        if self.tmp.exists():
            shutil.rmtree(self.tmp)
        self.writer = Writer(self.tmp, version=8, storage_plugin=StoragePlugin.MCAP)
        if compression == "zstd":
            self.writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self.writer.open()
        self.conns: dict[str, Any] = {}
        self.static: dict[str, np.ndarray] = {}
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
        if self.steps == 0:
            self.meta |= {"world": world.name, "control_dt": float(world.control_dt)}
            self.meta["margins"] = {k: float(v) for k, v in world.margins.items()}
            self.meta["goal_slack"] = float(getattr(world, "goal_slack", 0.0))
            self.meta["tool_rotations"] = obs.tool_rotations is not None
            self._write_latched(obs, cams, stamp)
        moved = self._write_cameras(cams, stamp)
        self._write_state(obs, stamp, moved)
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
            self._write(
                self.topics.camera("color", name), msg.image(rgb, "rgb8", stamp, frame), stamp
            )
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

    def _write_state(self, obs: Observation, stamp: int, moved: list[Any]) -> None:
        q, qd = np.asarray(obs.q, float), np.asarray(obs.qd, float)
        closed = np.asarray(obs.gripper_closed, bool)
        if len(q) != len(self.agents):
            raise GocError(f"observation has {len(q)} agents, the recording {len(self.agents)}")
        pos = np.hstack([q, closed[:, None].astype(float)]).reshape(-1)
        vel = np.hstack([qd, np.zeros((len(q), 1))]).reshape(-1)
        names = joint_names(self.agents)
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
        ]
        self._write(self.topics.tf, msg.tf_message(tools + moved), stamp)
        if self.real:
            return  # a real robot knows neither the true keypoints nor a world time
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

        Returns:
            ``{path, bytes, steps, frames, bytes_per_frame, write_s_per_step}``.
        """
        for row in [] if self.real else decisions(records):
            self._write(self.topics.decisions, msg.string(json.dumps(row)), round(row["t"] * 1e9))
        self.writer.close()
        mcap = next(self.tmp.glob("*.mcap"))
        mcap.replace(self.path)
        shutil.rmtree(self.tmp)
        size = self.path.stat().st_size
        return {
            "path": str(self.path),
            "bytes": size,
            "steps": self.steps,
            "frames": self.frames,
            "bytes_per_frame": size / self.frames if self.frames else None,
            "bytes_per_step": size / self.steps if self.steps else None,
            "write_s_per_step": self.write_s / self.steps if self.steps else 0.0,
        }

    def abort(self) -> None:
        """Drop a half-written bag."""
        if self.tmp.exists():
            shutil.rmtree(self.tmp, ignore_errors=True)

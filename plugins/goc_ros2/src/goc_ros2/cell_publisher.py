"""A world's observations published as a ROS 2 cell would (``goc robot-sim``).

Stamps: the world time ``t`` as ROS time, ``round(t * 1e9)`` [ns] (:func:`stamp_of`).
:class:`CellPublisher` publishes every observation:

- per camera (``env.cameras``, on by default in robot-sim) the colour (``sensor_msgs/Image``
  ``rgb8``), the aligned depth (``16UC1`` [mm]) and ``CameraInfo`` in the optical frame
  ``{camera}_color_optical_frame``, whose pose under the world frame goes once on
  ``/tf_static`` (latched); a camera that moves goes on ``/tf``;
- the arms on ``/joint_states`` and ``/tf``: a world whose frames carry ``robots``
  (ManiSkill's Pandas) as the realsense recorder writes them
  (:class:`goc_bag.writer.RobotArms`: ``{agent}_`` prefixed URDF joints, the
  robot_state_publisher chain, fixed links on ``/tf_static``), any other agent as the
  project's joints ``{agent}/x, /y, /z`` [m], ``/theta`` [rad], ``/gripper`` (1 = closed)
  and its tool frame ``{agent}/tool`` (``R_x(theta)``, or the world's tool orientation);
- with ``profile=goc`` also the segmentation (``32SC1``), the true keypoints (a
  ``tf2_msgs/TFMessage`` on ``/goc/keypoints``) and the exact world time (``Float64``);
- on sim time ``/clock`` (``rosgraph_msgs/Clock``) = the world time, before the rest.

robot-sim also publishes the world's verdict after every step
(:meth:`CellPublisher.publish_verdict`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from goc_bag import messages as msg
from goc_bag.topics import optical_frame
from goc_bag.writer import ROBOTS, RobotArms, camera_pose, joint_state, tool_pose

from goc_framework.interfaces.world import Evaluation, Observation
from goc_ros2.dds import Bus
from goc_ros2.topics import CLOCK, VERDICT, CellTopics

MAX_DEPTH_M = 65.535
"""Largest depth a ``16UC1`` [mm] image holds [m] (beyond: no return, 0)."""
NS = 1_000_000_000
"""Nanoseconds per second."""


def stamp_of(t: float) -> int:
    """The ROS stamp [ns] of world time ``t`` [s]."""
    return round(float(t) * NS)


class CellPublisher:
    """Publishes a world's observations as a ROS 2 cell (see the module docstring).

    Args:
        bus: The DDS bus.
        topics: The cell's topics.
        agents: Agent names, in the world's order.
        profile: One of :data:`goc_ros2.sim_settings.PROFILES`.
        clock: Publish ``/clock`` (sim time) with every observation.
    """

    def __init__(
        self, bus: Bus, topics: CellTopics, agents: Sequence[str], profile: str, clock: bool
    ) -> None:
        self.bus, self.topics, self.agents = bus, topics, list(agents)
        self.truth = profile == "goc"
        self.clock = clock
        self.arms = RobotArms(self.agents, {}, topics.sensors.world_frame)
        self.static: dict[str, np.ndarray] = {}
        self.published = 0
        self._pubs: dict[str, Any] = {}

    def _put(self, topic: str, message: Any, qos: str = "reliable") -> None:
        if topic not in self._pubs:
            self._pubs[topic] = self.bus.publisher(topic, message.__msgtype__, qos=qos)
        self._pubs[topic].publish(message)

    def publish(self, obs: Observation) -> int:
        """Publish one observation; the first also goes out latched on ``tf_static``.

        Returns:
            Its stamp [ns].
        """
        stamp = stamp_of(obs.t)
        frames = obs.frames or {}
        cams = dict(frames.get("cameras") or {})
        robots = dict(frames.get(ROBOTS) or {})
        if self.clock:
            self._put(self.topics.clock, _clock(stamp))
        if self.published == 0:
            self.arms = RobotArms(self.agents, robots, self.topics.sensors.world_frame)
            self._put_static(cams, stamp)
        moved = self._put_cameras(cams, stamp)
        self._put_arms(obs, robots, moved, stamp)
        if self.truth:
            self._put_truth(obs, stamp)
        self.published += 1
        return stamp

    def publish_verdict(self, verdict: Evaluation, t: float) -> None:
        """The world's judgment of its true state now, on :data:`~goc_ros2.link.VERDICT`.

        ``std_msgs/String`` JSON ``{"success", "reason", "t"}``: what ``env=ros2`` judges a
        simulated cell's episode by (``judged_on: cell``).
        """
        data = {"success": bool(verdict.success), "reason": verdict.reason, "t": float(t)}
        self._put(VERDICT, msg.string(json.dumps(data)))

    def _put_static(self, cams: Mapping[str, Any], stamp: int) -> None:
        """The cameras' optical frames and the arms' fixed links on ``tf_static`` (latched)."""
        world = self.topics.sensors.world_frame
        tfs = []
        for name, c in sorted(cams.items()):
            self.static[name] = np.asarray(c["extrinsic"], float)
            pose = camera_pose(self.static[name])
            tfs.append(msg.transform(world, optical_frame(name), pose, stamp))
        tfs += self.arms.static(stamp)
        if tfs:
            self._put(self.topics.sensors.tf_static, msg.tf_message(tfs), qos="latched")

    def _put_cameras(self, cams: Mapping[str, Any], stamp: int) -> list[Any]:
        """Every camera's colour, depth (and segmentation) and info; the moved ones' poses."""
        sensors, world = self.topics.sensors, self.topics.sensors.world_frame
        moved = []
        for name, c in sorted(cams.items()):
            frame = optical_frame(name)
            depth = _returns(c["depth"])
            self._put(sensors.camera("color", name), msg.image(c["rgb"], "rgb8", stamp, frame))
            image = msg.depth_image(depth, "16UC1", stamp, frame)
            self._put(sensors.camera("depth", name), image)
            if self.truth and c.get("segmentation") is not None:
                seg = msg.image(c["segmentation"], "32SC1", stamp, frame)
                self._put(sensors.camera("segmentation", name), seg)
            info = msg.camera_info(c["intrinsic"], depth.shape, stamp, frame)
            self._put(sensors.camera("camera_info", name), info)
            extrinsic = np.asarray(c["extrinsic"], float)
            if name in self.static and not np.array_equal(extrinsic, self.static[name]):
                moved.append(msg.transform(world, frame, camera_pose(extrinsic), stamp))
        return moved

    def _put_arms(
        self, obs: Observation, robots: Mapping[str, Any], moved: list[Any], stamp: int
    ) -> None:
        """``joint_states`` and ``tf`` (tool frames, the arms' moving links, moved cameras)."""
        sensors = self.topics.sensors
        names, pos, vel = joint_state(self.agents, self.arms, obs, robots)
        self._put(sensors.joint_states, msg.joint_state(names, pos, vel, stamp))
        q, rot = np.asarray(obs.q, float), obs.tool_rotations
        tools = [
            msg.transform(
                sensors.world_frame,
                sensors.tool(a),
                tool_pose(q[j]) if rot is None else np.hstack([rot[j], q[j, :3, None]]),
                stamp,
            )
            for j, a in enumerate(self.agents)
            if a not in self.arms.models
        ]
        tools += self.arms.moving(robots, stamp)
        self._put(sensors.tf, msg.tf_message(tools + moved))

    def _put_truth(self, obs: Observation, stamp: int) -> None:
        """``profile=goc``: the true keypoints and the exact world time [s]."""
        sensors = self.topics.sensors
        points = [
            msg.transform(
                sensors.world_frame, k, np.hstack([np.eye(3), np.asarray(p, float)[:, None]]), stamp
            )
            for k, p in sorted(obs.keypoints.items())
        ]
        if points:
            self._put(sensors.keypoints, msg.tf_message(points))
        self._put(sensors.world_time, msg.float64(obs.t))


def _returns(depth: Any) -> np.ndarray:
    """Depth [m] a ``16UC1`` image can hold: NaN, inf, negative or beyond 65.535 m -> 0."""
    d = np.asarray(depth, float)
    ok = np.isfinite(d) & (d >= 0.0) & (d < MAX_DEPTH_M)
    return np.where(ok, d, 0.0)


def _clock(stamp: int) -> Any:
    """A ``rosgraph_msgs/Clock`` at ``stamp`` [ns]."""
    sec, nsec = divmod(int(stamp), NS)
    return msg.T[CLOCK](clock=msg.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec))

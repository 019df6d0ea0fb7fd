"""``goc robot-sim``: a world served as a simulated ROS 2 cell over DDS.

The world (``env=kinematic``, ``env=maniskill``, ...) is reset once; then, every control
period, robot-sim publishes its observation as a ROS 2 cell would (stamps: the world time
``t`` as ROS time, ``round(t * 1e9)`` [ns]) and moves the arms by the commands it received
(:class:`CommandInbox`):

- per camera (``env.cameras``, on by default here) the colour (``sensor_msgs/Image``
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

Commands, per arm: the newest ``geometry_msgs/TwistStamped`` on the twist topic (the world
frame; ``positions[0] = q + v dt``, ``theta`` turned by the angular velocity along the
tool's theta axis: world ``x`` for the ``goc`` convention, the tool's ``y`` axis ``R[:, 1]``
for ``approach``), or the newest ``geometry_msgs/PoseStamped`` (its position, ``theta`` of
its orientation) where that arrived after the twist; the gripper from the newest
``std_msgs/Bool`` (``true`` closes). An arm whose newest command is older than
``hold_timeout`` (received that long ago in real time; stamped that long before the world
time on sim time) holds: ``positions[0]`` = its ``q``, velocity 0, its gripper as it is;
each stall is logged once.

Pacing: in real time (the kinematic world) one step per ``control_dt`` of wall time
(``time.monotonic``; a step whose period had already passed counts as late, and the
schedule restarts from it). On sim time (``/clock``, ROS 2's ``use_sim_time``) robot-sim
waits after each observation until every arm's answer to it arrived (a twist or pose whose
header stamp equals the observation's) or ``command_timeout`` [s, wall] passed, then
steps: a slow simulator and the planner run in lockstep.

The episode ends at ``max_time`` of world time, when the world ends it, or on SIGTERM or
SIGINT: the arms then hold (no further step), the last observation is out, and the world's
verdict (``evaluate()`` after ``settle()``) with the loop's counts goes to
``record_verdict`` as JSON (:meth:`SimResult.verdict`).
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import signal
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from goc_bag import messages as msg
from goc_bag.arms import CONVENTIONS, rotation_of, theta_of
from goc_bag.topics import optical_frame
from goc_bag.writer import ROBOTS, RobotArms, camera_pose, joint_state, tool_pose
from omegaconf import DictConfig, OmegaConf

from goc_framework import registry
from goc_framework.errors import ConfigError, ParameterError, choices
from goc_framework.interfaces.options import choice_param, flag_param, integer_param, real_param
from goc_framework.interfaces.world import Command, Evaluation, Observation, World
from goc_framework.model.graph import TaskGraph
from goc_ros2.dds import Bus, Subscription
from goc_ros2.topics import BOOL, CLOCK, POSE, TWIST, VERDICT, CellTopics

log = logging.getLogger("goc.robot_sim")

PROFILES = ("realsense", "goc")
"""``robot_sim.profile``: the RealSense driver's camera topics, or the project's (and truth)."""
REAL_TIME_WORLDS = ("kinematic",)
"""Worlds that step faster than real time: ``sim_time: auto`` runs them on the wall clock."""
NOT_SERVED = ("ros2",)
"""Worlds robot-sim cannot serve (``env=ros2`` is the other side of the wire)."""
POLL_S = 0.1
"""Longest one wait for commands on sim time [s, wall]: how soon a signal is seen."""
MAX_DEPTH_M = 65.535
"""Largest depth a ``16UC1`` [mm] image holds [m] (beyond: no return, 0)."""
MIN_QUATERNION = 1e-6
"""Smallest norm of a pose's quaternion taken for an orientation."""
DOMAIN_IDS = (0, 232)
"""Valid DDS domain ids (ROS 2's ``ROS_DOMAIN_ID`` range)."""
NS = 1_000_000_000
"""Nanoseconds per second."""


def stamp_of(t: float) -> int:
    """The ROS stamp [ns] of world time ``t`` [s]."""
    return round(float(t) * NS)


# --- configuration ----------------------------------------------------------------------


@dataclass(frozen=True)
class Settings:
    """The ``robot_sim`` node (``conf/goc_robot_sim.yaml``), checked.

    Attributes:
        domain_id: The DDS domain (0..232).
        loopback: DDS on the loopback interface only.
        profile: One of :data:`PROFILES`.
        topics: Topic overrides (:meth:`goc_ros2.topics.CellTopics.from_config` keys).
        convention: ``auto``, ``goc`` or ``approach`` (see the module docstring).
        sim_time: ``None`` (auto: :data:`REAL_TIME_WORLDS` on the wall clock), or whether
            to run on sim time.
        hold_timeout: Age after which an arm's command is stale and it holds [s].
        command_timeout: Longest wait for an observation's answers on sim time [s, wall].
        max_time: World time the episode ends at [s] (``None``: no limit).
        record_verdict: Where the verdict goes (``None``: ``<run dir>/verdict.json``).
    """

    domain_id: int = 0
    loopback: bool = False
    profile: str = "realsense"
    topics: dict[str, str] = field(default_factory=dict)
    convention: str = "auto"
    sim_time: bool | None = None
    hold_timeout: float = 0.5
    command_timeout: float = 2.0
    max_time: float | None = 60.0
    record_verdict: str | None = None

    @classmethod
    def from_config(cls, node: Mapping[str, Any] | None) -> Settings:
        """The settings of a ``robot_sim`` mapping (missing keys keep their defaults).

        Raises:
            ConfigError: An unknown key or a bad value, named ``robot_sim.KEY``.
        """
        data = dict(node or {})
        valid = list(cls.__dataclass_fields__)
        unknown = set(data) - set(valid)
        if unknown:
            raise ConfigError(
                f"unknown robot_sim key(s) {choices(unknown)}; valid: {choices(valid)}"
            )
        try:
            return cls(**_checked({**_defaults(cls), **data}))
        except ParameterError as exc:
            raise exc.under("robot_sim") from None

    def topic_set(self) -> CellTopics:
        """The topics both sides use (``profile`` with ``topics`` over it).

        Raises:
            ConfigError: An unknown topic key (``robot_sim.topics.KEY``).
        """
        try:
            return CellTopics.from_config(self.topics, self.profile)
        except ConfigError as exc:
            raise ConfigError(f"robot_sim.topics: {exc}") from None

    def on_sim_time(self, world: World) -> bool:
        """Whether ``world`` runs on sim time (``sim_time``, or auto by its name)."""
        return self.sim_time if self.sim_time is not None else world.name not in REAL_TIME_WORLDS

    def tool_convention(self, obs: Observation) -> str:
        """The convention twists and poses are read by (auto: by the world's tool frames)."""
        if self.convention != "auto":
            return self.convention
        return "goc" if obs.tool_rotations is None else "approach"


def _defaults(cls: type[Settings]) -> dict[str, Any]:
    """Every field's default value."""
    out: dict[str, Any] = {}
    for name, f in cls.__dataclass_fields__.items():
        out[name] = f.default_factory() if callable(f.default_factory) else f.default
    return out


def _checked(data: dict[str, Any]) -> dict[str, Any]:
    """Every value of the ``robot_sim`` node checked and converted (see :class:`Settings`).

    Raises:
        ParameterError: A value out of its range, named by its key.
    """
    low, high = DOMAIN_IDS
    sim_time = data["sim_time"]
    if sim_time not in ("auto", None) and not isinstance(sim_time, bool):
        raise ParameterError("sim_time", f" must be auto, true or false, got {sim_time!r}")
    topics = data["topics"] if data["topics"] is not None else {}
    if not isinstance(topics, Mapping):
        raise ParameterError("topics", f" must be a mapping of topic keys, got {topics!r}")
    max_time = data["max_time"]
    verdict = data["record_verdict"]
    return {
        "domain_id": integer_param("domain_id", data["domain_id"], low=low, high=high),
        "loopback": flag_param("loopback", data["loopback"]),
        "profile": choice_param("profile", data["profile"], PROFILES),
        "topics": {str(k): str(v) for k, v in topics.items() if v is not None},
        "convention": choice_param("convention", data["convention"], ("auto", *CONVENTIONS)),
        "sim_time": None if sim_time in ("auto", None) else bool(sim_time),
        "hold_timeout": real_param("hold_timeout", data["hold_timeout"], low=0.0, strict=True),
        "command_timeout": real_param(
            "command_timeout", data["command_timeout"], low=0.0, strict=True
        ),
        "max_time": None
        if max_time is None
        else real_param("max_time", max_time, low=0.0, strict=True, finite=False),
        "record_verdict": None if verdict in (None, "") else str(verdict),
    }


# --- the cell's messages ------------------------------------------------------------------


class CellPublisher:
    """Publishes a world's observations as a ROS 2 cell (see the module docstring).

    Args:
        bus: The DDS bus.
        topics: The cell's topics.
        agents: Agent names, in the world's order.
        profile: One of :data:`PROFILES`.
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


# --- the planner's commands ---------------------------------------------------------------


@dataclass
class Received:
    """One command message and when it came.

    Attributes:
        message: The message.
        received_ns: ``time.monotonic_ns`` at its arrival [ns].
        stamp_ns: Its header stamp [ns] (0 for an unstamped message).
    """

    message: Any
    received_ns: int
    stamp_ns: int = 0


@dataclass
class ArmInbox:
    """One arm's subscriptions and the newest of each command.

    Attributes:
        agent: The arm's agent name.
        subscriptions: ``twist``, ``pose`` and ``gripper`` subscriptions.
        twist: The newest usable twist.
        pose: The newest usable pose.
        gripper: The newest gripper command.
        answered: Stamps [ns] of the twists and poses received not older than the last
            observation (sim time's lockstep).
        holding: Whether the arm held at the last step (a stall is logged once).
        stalls: How many times it began to hold.
        held_steps: Steps it held.
    """

    agent: str
    subscriptions: dict[str, Subscription]
    twist: Received | None = None
    pose: Received | None = None
    gripper: Received | None = None
    answered: set[int] = field(default_factory=set)
    holding: bool = False
    stalls: int = 0
    held_steps: int = 0

    def motion(self) -> Received | None:
        """The command to move by: the newest of :attr:`twist` and :attr:`pose`."""
        if self.pose is not None and (
            self.twist is None or self.pose.received_ns > self.twist.received_ns
        ):
            return self.pose
        return self.twist


class CommandInbox:
    """The planner's commands for every arm, turned into the world's :class:`Command`.

    Args:
        bus: The DDS bus.
        topics: The cell's topics (``commands``: twist, pose, gripper per arm).
        agents: Agent names, in the world's order.

    Attributes:
        arms: One :class:`ArmInbox` per agent, in order.
    """

    def __init__(self, bus: Bus, topics: CellTopics, agents: Sequence[str]) -> None:
        self.world_frame = topics.sensors.world_frame
        cmd = topics.commands
        kinds = {"twist": TWIST, "pose": POSE, "gripper": BOOL}
        self.arms = [
            ArmInbox(a, {k: bus.subscribe(cmd.of(k, a), t, qos="sensor") for k, t in kinds.items()})
            for a in agents
        ]
        self._refused: set[tuple[str, str, str]] = set()

    @property
    def subscriptions(self) -> list[Subscription]:
        """Every arm's subscriptions (for ``bus.wait``)."""
        return [s for arm in self.arms for s in arm.subscriptions.values()]

    def drain(self, since_ns: int) -> None:
        """Take every message received; keep the newest of each kind per arm.

        Args:
            since_ns: The last observation's stamp [ns]: answers to older ones are
                forgotten.
        """
        for arm in self.arms:
            for kind, sub in arm.subscriptions.items():
                for message, received in sub.take():
                    self._keep(arm, kind, message, int(received))
            arm.answered = {s for s in arm.answered if s >= since_ns}

    def _keep(self, arm: ArmInbox, kind: str, message: Any, received: int) -> None:
        if kind == "gripper":
            arm.gripper = Received(message, received)
            return
        frame = str(message.header.frame_id)
        if frame not in ("", self.world_frame):
            self._refuse(
                arm, kind, f"in frame {frame!r} (commands must be in {self.world_frame!r})"
            )
            return
        values = _numbers(message)
        if not np.all(np.isfinite(values)):
            self._refuse(arm, kind, "with a NaN or infinite value")
            return
        if kind == "pose" and np.linalg.norm(values[3:]) < MIN_QUATERNION:
            self._refuse(arm, kind, "with a zero quaternion")
            return
        entry = Received(message, received, msg.stamp_ns(message))
        if kind == "twist":
            arm.twist = entry
        else:
            arm.pose = entry
        arm.answered.add(entry.stamp_ns)

    def _refuse(self, arm: ArmInbox, kind: str, why: str) -> None:
        """Log once per arm, kind and reason that such messages are ignored."""
        if (arm.agent, kind, why) not in self._refused:
            self._refused.add((arm.agent, kind, why))
            log.warning("%s: %s %s ignored", arm.agent, kind, why)

    def answered(self, stamp: int) -> bool:
        """Whether every arm's twist or pose answering the observation at ``stamp`` came."""
        return all(stamp in arm.answered for arm in self.arms)

    def command(self, obs: Observation, dt: float, fresh: FreshRule, convention: str) -> Command:
        """The command of the newest fresh messages (a stale arm holds, see the module).

        Args:
            obs: The observation the command acts from.
            dt: The world's control period [s].
            fresh: Whether a message is recent enough to act on.
            convention: The tool convention theta is read by (:data:`CONVENTIONS`).
        """
        q = np.asarray(obs.q, float)
        target, velocity = q.copy(), np.zeros_like(q)
        close = np.asarray(obs.gripper_closed, bool).copy()
        for j, arm in enumerate(self.arms):
            entry = arm.motion()
            if entry is None or not fresh(entry):
                self._hold(arm, obs.t, entry is None)
                continue
            if arm.holding:
                log.info("%s: commands again at t=%.3f s, moving", arm.agent, obs.t)
                arm.holding = False
            rot = _tool_rotation(obs, j, convention)
            if entry is arm.twist:
                velocity[j] = twist_velocity(entry.message, rot, convention)
                target[j] = q[j] + velocity[j] * dt
            else:
                target[j] = pose_target(entry.message, q[j, 3], convention)
                velocity[j] = (target[j] - q[j]) / dt
            if arm.gripper is not None:
                close[j] = bool(arm.gripper.message.data)
        return Command(dt, target[None], velocity[None], close)

    def _hold(self, arm: ArmInbox, t: float, never: bool) -> None:
        arm.held_steps += 1
        if arm.holding:
            return
        arm.holding = True
        arm.stalls += 1
        why = "no command yet" if never else "no fresh command"
        log.info("%s: %s at t=%.3f s, holding", arm.agent, why, t)


class FreshRule:
    """Whether a command is recent enough to act on.

    Real time: received within ``hold_timeout``; sim time: stamped within it of the world
    time.

    Args:
        hold_timeout: Largest age of a command an arm acts on [s].
        sim_time: Judge by stamps against the world time instead of arrival times.
    """

    def __init__(self, hold_timeout: float, sim_time: bool) -> None:
        self.limit_ns = round(hold_timeout * NS)
        self.sim_time = sim_time
        self.now_ns = 0

    def at(self, t: float) -> FreshRule:
        """Set the present: world time ``t`` [s] (sim time) or the wall clock (real time)."""
        self.now_ns = stamp_of(t) if self.sim_time else time.monotonic_ns()
        return self

    def __call__(self, entry: Received) -> bool:
        """Whether ``entry`` is not older than ``hold_timeout``."""
        age = self.now_ns - (entry.stamp_ns if self.sim_time else entry.received_ns)
        return age <= self.limit_ns


def _numbers(message: Any) -> list[float]:
    """The values of a ``TwistStamped`` or ``PoseStamped`` a command is made of."""
    if hasattr(message, "twist"):
        lin, ang = message.twist.linear, message.twist.angular
        return [lin.x, lin.y, lin.z, ang.x, ang.y, ang.z]
    p, o = message.pose.position, message.pose.orientation
    return [p.x, p.y, p.z, o.x, o.y, o.z, o.w]


def _tool_rotation(obs: Observation, j: int, convention: str) -> np.ndarray:
    """Arm ``j``'s tool orientation: the world's, or that of its ``theta`` by ``convention``."""
    if obs.tool_rotations is not None:
        return np.asarray(obs.tool_rotations[j], float)
    return rotation_of(float(obs.q[j, 3]), convention)


def twist_velocity(twist: Any, rotation: np.ndarray, convention: str) -> np.ndarray:
    """``(vx, vy, vz, theta rate)`` of a ``TwistStamped`` in the world frame.

    Args:
        twist: The ``geometry_msgs/TwistStamped``.
        rotation: ``(3, 3)`` the tool's orientation in the world.
        convention: ``goc`` (theta turns about world ``x``) or ``approach`` (about the
            tool's ``y`` axis ``R[:, 1]``).

    Returns:
        ``(4,)`` [m/s, rad/s]: the linear velocity, and the angular velocity's component
        along the theta axis.
    """
    lin, ang = twist.twist.linear, twist.twist.angular
    axis = np.eye(3)[0] if convention == "goc" else np.asarray(rotation, float)[:, 1]
    rate = float(np.dot([ang.x, ang.y, ang.z], axis))
    return np.array([lin.x, lin.y, lin.z, rate], float)


def pose_target(pose: Any, theta_now: float, convention: str) -> np.ndarray:
    """``q = (x, y, z, theta)`` of a ``PoseStamped``, ``theta`` the nearest turn to ``theta_now``.

    Args:
        pose: The ``geometry_msgs/PoseStamped`` (world frame).
        theta_now: The arm's present ``theta`` [rad].
        convention: One of :data:`CONVENTIONS`.
    """
    p, o = pose.pose.position, pose.pose.orientation
    theta = theta_of(msg.rotation(np.array([o.x, o.y, o.z, o.w])), convention)
    theta = theta_now + math.remainder(theta - theta_now, 2 * math.pi)
    return np.array([p.x, p.y, p.z, theta], float)


# --- the loop ------------------------------------------------------------------------------


@dataclass
class SimResult:
    """How the episode went.

    Attributes:
        ended: ``max_time``, ``episode_over`` or ``signal``.
        t: The world time at the end [s].
        steps: Steps taken.
        late_steps: Real time: steps taken after their period had passed.
        timeouts: Sim time: steps taken without every arm's answer.
        holds: Per agent, how many times it began to hold.
        held_steps: Per agent, steps it held.
        published: Observations published.
    """

    ended: str
    t: float
    steps: int
    late_steps: int
    timeouts: int
    holds: dict[str, int]
    held_steps: dict[str, int]
    published: int

    def verdict(self, world: World, sim_time: bool) -> dict[str, Any]:
        """``verdict.json``: the world's ``evaluate()`` and this result's counts."""
        evaluation = world.evaluate()
        return {
            "success": bool(evaluation.success),
            "reason": evaluation.reason,
            "info": evaluation.info,
            "world": world.name,
            "sim_time": sim_time,
            "ended": self.ended,
            "t": self.t,
            "steps": self.steps,
            "late_steps": self.late_steps,
            "timeouts": self.timeouts,
            "holds": sum(self.holds.values()),
            "held_steps": sum(self.held_steps.values()),
            "holds_by_agent": self.holds,
            "held_steps_by_agent": self.held_steps,
            "published": self.published,
        }


class RobotSim:
    """One episode of a world served on the wire (see the module docstring).

    Args:
        world: The world (not reset yet).
        bus: The DDS bus.
        settings: The ``robot_sim`` node.
        agents: The task's agent names, in order.
        stop: Set to end the episode (the signal handlers set it).
    """

    def __init__(
        self,
        world: World,
        bus: Bus,
        settings: Settings,
        agents: Sequence[str],
        stop: threading.Event,
    ) -> None:
        self.world, self.bus, self.settings, self.stop = world, bus, settings, stop
        self.sim_time = settings.on_sim_time(world)
        topics = settings.topic_set()
        self.cell = CellPublisher(bus, topics, agents, settings.profile, self.sim_time)
        self.inbox = CommandInbox(bus, topics, agents)
        self.fresh = FreshRule(settings.hold_timeout, self.sim_time)
        self.steps = self.late = self.timeouts = 0
        self._deadline = 0.0
        self._waiting = False

    def run(self, task: TaskGraph, seed: int) -> SimResult:
        """Reset the world, then publish, wait, step until the episode ends."""
        world, dt = self.world, float(self.world.control_dt)
        obs = world.reset(task, seed)
        convention = self.settings.tool_convention(obs)
        stamp = self.cell.publish(obs)
        log.info(
            "robot-sim: %s, %s, %d agent(s), on %s, control_dt %.3f s, convention %s",
            world.name,
            task.name,
            len(obs.q),
            "sim time (/clock)" if self.sim_time else "real time",
            dt,
            convention,
        )
        self._deadline = time.monotonic() + dt
        while (ended := self._ended(obs)) is None:
            if self.sim_time:
                self._await_answers(stamp)
            else:
                self._await_period(dt)
            if self.stop.is_set():
                continue
            self.inbox.drain(stamp)
            command = self.inbox.command(obs, dt, self.fresh.at(obs.t), convention)
            obs = world.step(command)
            self.steps += 1
            stamp = self.cell.publish(obs)
            self.cell.publish_verdict(world.evaluate(), obs.t)
        return SimResult(
            ended=ended,
            t=float(obs.t),
            steps=self.steps,
            late_steps=self.late,
            timeouts=self.timeouts,
            holds={a.agent: a.stalls for a in self.inbox.arms},
            held_steps={a.agent: a.held_steps for a in self.inbox.arms},
            published=self.cell.published,
        )

    def _ended(self, obs: Observation) -> str | None:
        """Why the episode is over, or ``None``."""
        if self.stop.is_set():
            return "signal"
        max_time = self.settings.max_time
        if max_time is not None and obs.t >= max_time:
            return "max_time"
        return "episode_over" if self.world.episode_over else None

    def _await_period(self, dt: float) -> None:
        """Real time: sleep until this step's period is over (a late step restarts it)."""
        now = time.monotonic()
        if now > self._deadline:
            if self.late == 0:
                log.warning(
                    "step %d is %.1f ms late: the world (or the machine) is slower than real "
                    "time; robot_sim.sim_time=true steps in lockstep with the planner",
                    self.steps + 1,
                    1e3 * (now - self._deadline),
                )
            self.late += 1
            self._deadline = now
        else:
            self.stop.wait(self._deadline - now)
        self._deadline += dt

    def _await_answers(self, stamp: int) -> None:
        """Sim time: wait until every arm answered ``stamp`` or ``command_timeout`` passed."""
        deadline = time.monotonic() + self.settings.command_timeout
        subs = self.inbox.subscriptions
        self.inbox.drain(stamp)
        while not self.stop.is_set() and not self.inbox.answered(stamp):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self._timed_out(stamp)
                return
            self.bus.wait(subs, min(remaining, POLL_S))
            self.inbox.drain(stamp)
        self._waiting = False

    def _timed_out(self, stamp: int) -> None:
        """Count a step without every answer; log the first of a run of them."""
        self.timeouts += 1
        if not self._waiting:
            missing = [a.agent for a in self.inbox.arms if stamp not in a.answered]
            log.info(
                "no answer from %s to t=%.3f s within command_timeout=%g s; stepping "
                "without it (logged once until answers come again)",
                ", ".join(missing),
                stamp / NS,
                self.settings.command_timeout,
            )
        self._waiting = True


# --- the job ----------------------------------------------------------------------------


@contextlib.contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """An event SIGTERM and SIGINT set (in the main thread; elsewhere only the event).

    The handlers only set the event (no logging inside a signal handler); the previous
    handlers come back on exit.
    """
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum: int, frame: Any) -> None:
        stop.set()

    previous = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield stop
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def make_world(cfg: DictConfig) -> World:
    """The world ``cfg.env`` names; ``cameras: null`` (the default) renders.

    Raises:
        ConfigError: ``env=ros2`` or a bad world parameter (naming ``env.KEY``).
        PluginError: An unknown world.
    """
    data = OmegaConf.to_container(cfg.env, resolve=True)
    assert isinstance(data, dict)
    name = str(data.pop("name", ""))
    if name in NOT_SERVED:
        raise ConfigError(
            f"env={name} is the planner's side of the wire; goc robot-sim serves a world "
            "(env=kinematic, env=maniskill, ...)"
        )
    if "cameras" in data and data["cameras"] is None:
        data["cameras"] = True  # a cell has cameras
    world = registry.create("env", name, config_key="env", **data)
    assert isinstance(world, World)
    return world


def _check_no_disturbance(cfg: DictConfig) -> None:
    kind = str(cfg.get("disturbance", {}).get("kind", "none"))
    if kind != "none":
        raise ConfigError(
            f"disturbance={kind}: goc robot-sim applies no disturbances (disturbance=none)"
        )


def robot_sim_job(cfg: DictConfig) -> dict[str, Any]:
    """The Hydra task function of ``goc robot-sim``: serve one episode, write its verdict.

    Returns:
        The verdict (also written to ``robot_sim.record_verdict``).

    Raises:
        ConfigError: A bad ``robot_sim`` key, top-level key, world or disturbance.
    """
    from hydra.core.hydra_config import HydraConfig

    from goc_framework.experiments.metrics import write_json
    from goc_framework.experiments.run import check_settings
    from goc_framework.model.task_file import load_task

    hydra_cfg = HydraConfig.get()
    check_settings(cfg, hydra_cfg)
    node = OmegaConf.to_container(cfg.robot_sim, resolve=True) if "robot_sim" in cfg else {}
    assert isinstance(node, dict)
    settings = Settings.from_config(node)
    settings.topic_set()
    _check_no_disturbance(cfg)
    out_dir = Path(hydra_cfg.runtime.output_dir)
    path = Path(settings.record_verdict) if settings.record_verdict else out_dir / "verdict.json"
    task = load_task(str(cfg.task))
    world = make_world(cfg)
    try:
        bus = Bus(domain_id=settings.domain_id, loopback=settings.loopback)
        try:
            with stop_on_signals() as stop:
                sim = RobotSim(world, bus, settings, [a.name for a in task.agents], stop)
                result = sim.run(task, int(cfg.seed))
            world.settle()
            verdict = result.verdict(world, sim.sim_time)
        finally:
            bus.close()
    finally:
        world.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, verdict)
    log.info(
        "robot-sim ended (%s) at t=%.3f s: success=%s, %d steps, %d late, %d holds -> %s",
        result.ended,
        result.t,
        verdict["success"],
        result.steps,
        result.late_steps,
        verdict["holds"],
        path,
    )
    return verdict

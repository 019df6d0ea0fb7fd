"""The planner's commands to ``goc robot-sim``, per arm, turned into the world's command.

Commands, per arm: the newest ``geometry_msgs/TwistStamped`` on the twist topic (the world
frame; ``positions[0] = q + v dt``, ``theta`` turned by the angular velocity along the
tool's theta axis: world ``x`` for the ``goc`` convention, the tool's ``y`` axis ``R[:, 1]``
for ``approach``), or the newest ``geometry_msgs/PoseStamped`` (its position, ``theta`` of
its orientation) where that arrived after the twist; the gripper from the newest
``std_msgs/Bool`` (``true`` closes). An arm whose newest command is older than
``hold_timeout`` (received that long ago in real time; stamped that long before the world
time on sim time, :class:`FreshRule`) holds: ``positions[0]`` = its ``q``, velocity 0, its
gripper as it is; each stall is logged once.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from goc_bag import messages as msg
from goc_bag.arms import rotation_of, theta_of

from goc_framework.interfaces.world import Command, Observation
from goc_ros2.cell_publisher import NS, stamp_of
from goc_ros2.dds import Bus, Subscription
from goc_ros2.topics import BOOL, POSE, TWIST, CellTopics

log = logging.getLogger("goc.robot_sim")

MIN_QUATERNION = 1e-6
"""Smallest norm of a pose's quaternion taken for an orientation."""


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
            convention: The tool convention theta is read by
                (:data:`goc_bag.arms.CONVENTIONS`).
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
        convention: One of :data:`goc_bag.arms.CONVENTIONS`.
    """
    p, o = pose.pose.position, pose.pose.orientation
    theta = theta_of(msg.rotation(np.array([o.x, o.y, o.z, o.w])), convention)
    theta = theta_now + math.remainder(theta - theta_now, 2 * math.pi)
    return np.array([p.x, p.y, p.z, theta], float)

"""The planner's command as ROS 2 messages: per arm a twist, a pose target and the gripper.

A :class:`~goc_framework.interfaces.world.Command` answers the observation ``q`` it was
planned from; its first sample ``positions[0]`` is where each tool should be one sample
spacing ``dt`` later. Per arm ``j``:

- twist (``geometry_msgs/TwistStamped``, world frame, MoveIt Servo's ``delta_twist_cmds``):
  ``linear = (positions[0, j, :3] - q[j, :3]) / dt`` [m/s] and ``angular = w a`` [rad/s]
  with ``w = wrap(positions[0, j, 3] - q[j, 3]) / dt`` (the difference wrapped to
  ``[-pi, pi)``) and ``a`` the tool's theta axis in the world: world ``x`` for the ``goc``
  convention, the present tool ``y`` axis ``R[:, 1]`` for ``approach``
  (:mod:`goc_bag.arms`);
- pose (``geometry_msgs/PoseStamped``, world frame): ``positions[0, j]`` with the
  orientation of its ``theta`` by the arm's convention (``approach``: at the present yaw);
- gripper (``std_msgs/Bool``): ``gripper_close[j]``.

Every stamped message carries the header stamp of the observation it answers and the world
frame. A stop is a zero twist, the present pose and the grippers as last commanded.
:func:`plan_markers` and :func:`graph_message` are for a ROS user's tools (RViz, ``ros2
topic echo``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from goc_bag import messages as msg
from goc_bag.arms import rotation_of

from goc_framework.interfaces.world import Command

T = msg.T
PLAN_NS = "goc_plan"
"""``ns`` of the plan's line strips (one per arm, ``id`` = the agent's index)."""
PLAN_WIDTH = 0.005
"""Line width of a plan's strip [m]."""


@dataclass(frozen=True)
class ArmCommand:
    """One arm's messages for one control period.

    Attributes:
        twist: ``geometry_msgs/TwistStamped``.
        pose: ``geometry_msgs/PoseStamped``.
        gripper: ``std_msgs/Bool``.
        velocity: ``(4,)`` what the twist commands: ``(vx, vy, vz, theta rate)`` [m/s, rad/s].
    """

    twist: Any
    pose: Any
    gripper: Any
    velocity: np.ndarray


def theta_axis(convention: str, rotation: np.ndarray | None) -> np.ndarray:
    """The world axis ``theta`` turns the tool about (see the module docstring).

    Args:
        convention: ``goc`` or ``approach``.
        rotation: ``(3, 3)`` the tool's present orientation (needed by ``approach``).
    """
    if convention == "goc" or rotation is None:
        return np.array([1.0, 0.0, 0.0])
    return np.asarray(rotation, float)[:, 1].copy()


def target_rotation(theta: float, convention: str, rotation: np.ndarray | None) -> np.ndarray:
    """The tool orientation at ``theta`` [rad] by ``convention``.

    ``R_x(theta)`` (``goc``, or no present orientation), or ``approach``'s at the yaw of the
    present orientation ``rotation``.
    """
    if convention == "goc" or rotation is None:
        return rotation_of(theta, "goc")
    r = np.asarray(rotation, float)
    return rotation_of(theta, convention, float(np.arctan2(r[0, 1], -r[1, 1])))


def _vector(v: Sequence[float] | np.ndarray) -> Any:
    return T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def twist(velocity: np.ndarray, axis: np.ndarray, stamp: int, frame: str) -> Any:
    """A ``TwistStamped`` of ``(vx, vy, vz, theta rate)`` [m/s, rad/s] about ``axis``."""
    return T["geometry_msgs/msg/TwistStamped"](
        header=msg.header(stamp, frame),
        twist=T["geometry_msgs/msg/Twist"](
            linear=_vector(velocity[:3]), angular=_vector(float(velocity[3]) * axis)
        ),
    )


def pose(position: np.ndarray, rotation: np.ndarray, stamp: int, frame: str) -> Any:
    """A ``PoseStamped`` at ``position`` [m] with orientation ``rotation``."""
    qx, qy, qz, qw = msg.quaternion(rotation)
    return T["geometry_msgs/msg/PoseStamped"](
        header=msg.header(stamp, frame),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](
                x=float(position[0]), y=float(position[1]), z=float(position[2])
            ),
            orientation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        ),
    )


def gripper(close: bool) -> Any:
    """A ``std_msgs/Bool`` (``True`` closes)."""
    return T["std_msgs/msg/Bool"](data=bool(close))


def velocity(target: np.ndarray, q: np.ndarray, dt: float) -> np.ndarray:
    """``(target - q) / dt`` with the angle difference wrapped to ``[-pi, pi)`` [m/s, rad/s]."""
    delta = np.asarray(target, float) - np.asarray(q, float)
    delta[3] = math.remainder(float(delta[3]), 2 * math.pi)
    return delta / dt


def arm_command(
    command: Command,
    j: int,
    q: np.ndarray,
    rotation: np.ndarray | None,
    convention: str,
    stamp: int,
    frame: str,
) -> ArmCommand:
    """Arm ``j``'s messages answering the observation ``q`` (``(4,)``) at ``stamp`` [ns]."""
    target = np.asarray(command.positions[0, j], float)
    v = velocity(target, q, float(command.dt))
    return ArmCommand(
        twist(v, theta_axis(convention, rotation), stamp, frame),
        pose(target[:3], target_rotation(float(target[3]), convention, rotation), stamp, frame),
        gripper(bool(command.gripper_close[j])),
        v,
    )


def stop_command(
    q: np.ndarray,
    rotation: np.ndarray | None,
    convention: str,
    close: bool,
    stamp: int,
    frame: str,
) -> ArmCommand:
    """A stop: zero twist, the present pose ``q`` (``(4,)``), the gripper ``close``."""
    q = np.asarray(q, float)
    here = np.asarray(rotation, float) if rotation is not None else rotation_of(q[3], "goc")
    zero = np.zeros(4)
    return ArmCommand(
        twist(zero, theta_axis(convention, rotation), stamp, frame),
        pose(q[:3], here, stamp, frame),
        gripper(close),
        zero,
    )


def plan_markers(positions: np.ndarray, stamp: int, frame: str) -> Any:
    """``visualization_msgs/MarkerArray``: per arm a line strip through ``positions``.

    Args:
        positions: ``(H, M, 4)`` the horizon's configurations.
        stamp: Header stamp [ns].
        frame: The world frame.
    """
    positions = np.asarray(positions, float)
    markers = [_strip(j, positions[:, j, :3], stamp, frame) for j in range(positions.shape[1])]
    return T["visualization_msgs/msg/MarkerArray"](markers=markers)


def _strip(j: int, points: np.ndarray, stamp: int, frame: str) -> Any:
    marker: Any = T["visualization_msgs/msg/Marker"]  # its constants: class attributes
    hue = (0.1 + 0.6180339887 * j) % 1.0
    return marker(
        header=msg.header(stamp, frame),
        ns=PLAN_NS,
        id=j,
        type=marker.LINE_STRIP,
        action=marker.ADD,
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
        scale=T["geometry_msgs/msg/Vector3"](x=PLAN_WIDTH, y=0.0, z=0.0),
        color=T["std_msgs/msg/ColorRGBA"](r=1.0 - hue, g=hue, b=0.5, a=1.0),
        lifetime=T["builtin_interfaces/msg/Duration"](sec=1, nanosec=0),
        frame_locked=False,
        points=[T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]) for p in points.tolist()],
        colors=[],
        texture_resource="",
        texture=T["sensor_msgs/msg/CompressedImage"](
            header=msg.header(0, ""), format="", data=np.zeros(0, np.uint8)
        ),
        uv_coordinates=[],
        text="",
        mesh_resource="",
        mesh_file=T["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
        mesh_use_embedded_materials=False,
    )


def graph_message(
    structure: Mapping[str, Any],
    t: float,
    stamp: int,
    gripper_close: Sequence[bool],
    record: Any = None,
) -> Any:
    """``std_msgs/String``: the task graph's JSON with this cycle's state.

    Args:
        structure: The graph (:func:`goc_framework.experiments.graph_figure.graph_record`
            without ``final``).
        t: Episode time of the observation the command answers [s].
        stamp: Its header stamp [ns].
        gripper_close: The commanded gripper per agent (``True`` = closed).
        record: The planner's :class:`~goc_framework.interfaces.planner.CycleRecord` of
            the cycle (``None``: not known; ``remaining``, ``assignment`` and ``events``
            are then ``null``).
    """
    data = {
        **structure,
        "t": float(t),
        "stamp_ns": int(stamp),
        "gripper_close": [bool(c) for c in gripper_close],
        "remaining": None if record is None else list(record.remaining),
        "assignment": None if record is None else [int(a) for a in record.assign],
        "events": None if record is None else [dict(e) for e in record.events],
    }
    return msg.string(json.dumps(data))

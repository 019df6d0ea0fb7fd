"""The topics a ROS 2 cell and the planner exchange (``env.topics``, ``robot_sim.topics``).

Both sides of the wire read this one description: what the cell publishes (camera frames
by the RealSense driver's names or the project's, ``/tf``, ``/tf_static``,
``/joint_states``, ``/clock`` on sim time) and what the planner publishes (per arm a
MoveIt Servo twist, optionally a pose target, and a gripper command; the graph's state and
the plan for a ROS user's tools). Camera topics are templates in ``{camera}``, per-arm
topics in ``{agent}``. ROS 2 names a topic ``/x`` on DDS as ``rt/x``; :func:`dds_name`
does that.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from goc_bag.topics import Topics

from goc_framework.errors import ConfigError, choices

TWIST = "geometry_msgs/msg/TwistStamped"
POSE = "geometry_msgs/msg/PoseStamped"
BOOL = "std_msgs/msg/Bool"
STRING = "std_msgs/msg/String"
CLOCK = "rosgraph_msgs/msg/Clock"
MARKERS = "visualization_msgs/msg/MarkerArray"
VERDICT = "/goc/cell_verdict"
"""Where a cell may publish its own verdict: ``std_msgs/String`` JSON ``{"success": bool,
"reason": str, ...}``, its judgment of the goal now (every frame, or at least once after the
arms stopped); ``goc robot-sim`` publishes its world's after every step."""


@dataclass(frozen=True)
class CommandTopics:
    """What the planner publishes (templates in ``{agent}``).

    Attributes:
        twist: ``geometry_msgs/TwistStamped`` per arm, in the world frame: the linear
            velocity [m/s] and angular velocity [rad/s] that take the tool to the planner's
            next configuration in one control period (MoveIt Servo's
            ``~/delta_twist_cmds``).
        pose: ``geometry_msgs/PoseStamped`` per arm: the next configuration's tool pose in
            the world frame (published when ``env.command`` is ``pose`` or ``both``).
        gripper: ``std_msgs/Bool`` per arm: ``true`` closes the gripper.
        graph: ``std_msgs/String``: JSON of the graph, its remaining nodes and the
            assignment, every cycle.
        plan: ``visualization_msgs/MarkerArray``: each arm's horizon trajectory (a line
            strip) for RViz, every cycle.
    """

    twist: str = "/{agent}/servo_node/delta_twist_cmds"
    pose: str = "/{agent}/goc/pose_target"
    gripper: str = "/{agent}/goc/gripper_cmd"
    graph: str = "/goc/graph"
    plan: str = "/goc/plan"

    def of(self, key: str, agent: str) -> str:
        """The ``key`` topic of ``agent``."""
        return str(getattr(self, key)).replace("{agent}", agent)


@dataclass(frozen=True)
class CellTopics:
    """Both directions: the cell's sensors (:class:`goc_bag.topics.Topics`) and commands.

    Attributes:
        sensors: Camera, tf and joint-state topics (a profile's names).
        commands: The planner's topics.
        clock: ``rosgraph_msgs/Clock`` (sim time, ROS 2's ``use_sim_time``).
    """

    sensors: Topics
    commands: CommandTopics
    clock: str = "/clock"

    @classmethod
    def from_config(cls, data: Mapping[str, Any] | None, profile: str = "realsense") -> CellTopics:
        """Topics from a config mapping, over ``profile``'s sensor names.

        Keys: the sensor keys (``color``, ``tf``, ...), the command keys (``twist``,
        ``pose``, ...) and ``clock``.

        Raises:
            ConfigError: An unknown key or profile (the message lists the valid ones).
        """
        data = {k: v for k, v in dict(data or {}).items() if v is not None}
        sensor_keys = [f.name for f in dataclasses.fields(Topics)]
        command_keys = [f.name for f in dataclasses.fields(CommandTopics)]
        unknown = set(data) - set(sensor_keys) - set(command_keys) - {"clock"}
        if unknown:
            raise ConfigError(
                f"unknown topic key(s) {choices(unknown)}; valid: "
                f"{choices([*sensor_keys, *command_keys, 'clock'])}"
            )
        sensors = Topics.from_config({k: data[k] for k in sensor_keys if k in data}, profile)
        commands = CommandTopics(**{k: str(data[k]) for k in command_keys if k in data})
        return cls(sensors, commands, str(data.get("clock", "/clock")))


def dds_name(topic: str) -> str:
    """The DDS topic name ROS 2 gives ``topic`` (``/camera/color`` -> ``rt/camera/color``)."""
    return "rt/" + topic.lstrip("/")

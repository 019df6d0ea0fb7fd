"""Topic names and frame ids of a goc bag (configurable: ``record.topics``, ``replay.topics``).

Camera topics are templates: ``{camera}`` stands for a camera's name (``/{camera}/color/
image_raw`` becomes ``/left/color/image_raw``). Tool frames are ``tool_frame`` with
``{agent}`` replaced by the agent's name.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from goc_framework.errors import ConfigError, choices

CAMERA_KEYS = ("color", "depth", "segmentation", "camera_info")
"""Per-camera topic templates."""

PROFILES: dict[str, dict[str, str]] = {
    "goc": {},
    "realsense": {
        "color": "/camera/{camera}/color/image_raw",
        "depth": "/camera/{camera}/aligned_depth_to_color/image_raw",
        "camera_info": "/camera/{camera}/color/camera_info",
        "segmentation": "/camera/{camera}/segmentation/image_raw",
    },
}
"""Topic layouts by name (``replay.profile``): the project's own (``goc``, the defaults of
:class:`Topics`) and the RealSense ROS 2 driver's (``realsense``: ``realsense2_camera``
with ``camera_namespace:=camera`` and ``camera_name:=<camera>``; optical frames
``<camera>_color_optical_frame``). Compressed images are found on the same topics' image
transport suffixes ``/compressed`` and ``/compressedDepth``."""


@dataclass(frozen=True)
class Topics:
    """Where each message of a recording goes.

    Attributes:
        color: ``sensor_msgs/Image`` rgb8 per camera (template).
        depth: ``sensor_msgs/Image`` depth per camera (32FC1 [m] or 16UC1 [mm]; template).
        segmentation: ``sensor_msgs/Image`` 32SC1 object ids per camera (template; optional).
        camera_info: ``sensor_msgs/CameraInfo`` per camera (template).
        joint_states: ``sensor_msgs/JointState`` of every agent.
        tf: ``tf2_msgs/TFMessage`` of the agents' tool frames, every step.
        tf_static: ``tf2_msgs/TFMessage`` of the camera poses (latched).
        keypoints: ``tf2_msgs/TFMessage``, one transform per true keypoint (optional).
        scene: ``std_msgs/String`` JSON scene metadata (latched; optional for replay).
        world_time: ``std_msgs/Float64`` world time [s] exactly as the world reported it
            (stamps are integer nanoseconds; optional).
        decisions: ``std_msgs/String`` JSON of the recorded run's per-cycle decisions
            (optional).
        world_frame: Root frame of every pose.
        tool_frame: Child frame of an agent's tool on ``tf`` (template with ``{agent}``).
    """

    color: str = "/{camera}/color/image_raw"
    depth: str = "/{camera}/aligned_depth_to_color/image_raw"
    segmentation: str = "/{camera}/segmentation/image_raw"
    camera_info: str = "/{camera}/color/camera_info"
    joint_states: str = "/joint_states"
    tf: str = "/tf"
    tf_static: str = "/tf_static"
    keypoints: str = "/goc/keypoints"
    scene: str = "/goc/scene"
    world_time: str = "/goc/world_time"
    decisions: str = "/goc/decisions"
    world_frame: str = "world"
    tool_frame: str = "{agent}/tool"

    @classmethod
    def from_config(cls, data: Mapping[str, Any] | None, profile: str = "goc") -> Topics:
        """Topics from a config mapping over a profile's (missing keys keep its defaults).

        Args:
            data: Topic key -> name (``None`` values keep the profile's).
            profile: One of :data:`PROFILES`.

        Raises:
            ConfigError: An unknown key or profile, or a camera template without ``{camera}``.
        """
        if profile not in PROFILES:
            raise ConfigError(f"replay.profile={profile!r}; valid: {choices(PROFILES)}")
        given = {k: v for k, v in dict(data or {}).items() if v is not None}
        data = {**PROFILES[profile], **given}
        valid = [f.name for f in dataclasses.fields(cls)]
        unknown = set(data) - set(valid)
        if unknown:
            raise ConfigError(f"unknown topic key(s) {choices(unknown)}; valid: {choices(valid)}")
        topics = cls(**{k: str(v) for k, v in data.items()})
        for key in CAMERA_KEYS:
            if "{camera}" not in getattr(topics, key):
                raise ConfigError(f"topics.{key}={getattr(topics, key)!r} needs '{{camera}}'")
        return topics

    def camera(self, key: str, name: str) -> str:
        """The ``key`` topic (one of :data:`CAMERA_KEYS`) of camera ``name``."""
        return str(getattr(self, key)).replace("{camera}", name)

    def tool(self, agent: str) -> str:
        """The tool frame id of ``agent``."""
        return self.tool_frame.replace("{agent}", agent)

    def cameras_in(self, topics: list[str]) -> list[str]:
        """Names of the cameras whose ``color`` topic is among ``topics``, sorted."""
        head, _, tail = self.color.partition("{camera}")
        pattern = re.compile(re.escape(head) + "(.+)" + re.escape(tail) + "$")
        return sorted(m.group(1) for t in topics if (m := pattern.match(t)))


def optical_frame(camera: str) -> str:
    """The frame id of a camera's optical frame (OpenCV axes: x right, y down, z forward)."""
    return f"{camera}_color_optical_frame"

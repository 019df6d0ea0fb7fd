"""The ``robot_sim`` node of ``goc robot-sim`` (``conf/goc_robot_sim.yaml``), checked.

:class:`Settings` reads the node (missing keys keep their defaults) and refuses an unknown
key or a bad value by its name ``robot_sim.KEY``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from goc_bag.arms import CONVENTIONS

from goc_framework.errors import ConfigError, ParameterError, choices
from goc_framework.interfaces.options import choice_param, flag_param, integer_param, real_param
from goc_framework.interfaces.world import Observation, World
from goc_ros2.topics import CellTopics

PROFILES = ("realsense", "goc")
"""``robot_sim.profile``: the RealSense driver's camera topics, or the project's (and truth)."""
REAL_TIME_WORLDS = ("kinematic",)
"""Worlds that step faster than real time: ``sim_time: auto`` runs them on the wall clock."""
DOMAIN_IDS = (0, 232)
"""Valid DDS domain ids (ROS 2's ``ROS_DOMAIN_ID`` range)."""


@dataclass(frozen=True)
class Settings:
    """The ``robot_sim`` node (``conf/goc_robot_sim.yaml``), checked.

    Attributes:
        domain_id: The DDS domain (0..232).
        loopback: DDS on the loopback interface only.
        profile: One of :data:`PROFILES`.
        topics: Topic overrides (:meth:`goc_ros2.topics.CellTopics.from_config` keys).
        convention: ``auto``, ``goc`` or ``approach`` (:mod:`goc_ros2.command_inbox`).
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

"""The options of ``env=ros2`` that :class:`goc_ros2.world.Ros2World` checks itself.

Each parser takes the value of one ``env.KEY`` and returns it checked, or raises a
:class:`~goc_framework.errors.ParameterError` naming the key.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from goc_framework.errors import ParameterError
from goc_framework.interfaces.options import choice_param

COMMANDS = ("twist", "pose", "both")
"""``env.command``: what moves the arms (the gripper command always goes)."""
SIM_TIME = ("auto", "true", "false")
"""``env.sim_time``: follow ``/clock`` when it is published, always, or never."""


def cameras_param(value: Any) -> list[str] | None:
    """``env.cameras``: ``None`` (find them), or the names (``false``: none).

    Raises:
        ParameterError: Not null, a bool or a list of names.
    """
    if value is None or value is True:
        return None
    if value is False:
        return []
    if isinstance(value, str):
        return [value]
    if isinstance(value, Sequence) and all(isinstance(v, str) and v for v in value):
        return list(dict.fromkeys(value))
    raise ParameterError("cameras", f" must be null, true, false or a list of names, got {value!r}")


def sim_time_param(value: Any) -> str:
    """``env.sim_time`` as one of :data:`SIM_TIME`."""
    text = str(value).lower() if isinstance(value, bool) else value
    return choice_param("sim_time", text, SIM_TIME)

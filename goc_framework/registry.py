"""Plugins through Python entry points: every built-in plugin registers like a third party's.

Groups: ``goc_framework.waypoint_solvers``, ``goc_framework.timing_solvers``,
``goc_framework.horizon_solvers``, ``goc_framework.perception``, ``goc_framework.tasks``,
``goc_framework.envs``, ``goc_framework.planners``. Discovery reads metadata only; a
plugin's module is imported when the plugin is first used.
"""

from __future__ import annotations

import inspect
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from goc_framework.errors import ConfigError, PluginError, choices

GROUPS = {
    "waypoint": "goc_framework.waypoint_solvers",
    "timing": "goc_framework.timing_solvers",
    "horizon": "goc_framework.horizon_solvers",
    "perception": "goc_framework.perception",
    "tasks": "goc_framework.tasks",
    "env": "goc_framework.envs",
    "planner": "goc_framework.planners",
}
"""Short slot name -> entry-point group."""


def available(group: str) -> dict[str, EntryPoint]:
    """Registered plugins of a group by name (no import)."""
    return {ep.name: ep for ep in entry_points(group=GROUPS.get(group, group))}


def load(group: str, name: str) -> Any:
    """Import and return the object a plugin's entry point names.

    Raises:
        PluginError: Unknown name (the message lists the installed ones) or a failing import.
    """
    eps = available(group)
    if name not in eps:
        raise PluginError(f"unknown {group} plugin {name!r}; installed: {choices(eps)}")
    try:
        return eps[name].load()
    except Exception as exc:  # a broken plugin must not break the others
        raise PluginError(
            f"{group} plugin {name!r} ({eps[name].value}) fails to load: {exc}"
        ) from exc


def create(group: str, name: str, **params: Any) -> Any:
    """Instantiate a plugin class with keyword parameters.

    Raises:
        ConfigError: A parameter the plugin does not take (the message lists valid ones).
    """
    cls = load(group, name)
    sig = inspect.signature(cls)
    accepted = [p for p in sig.parameters.values() if p.kind is not p.VAR_KEYWORD]
    if not any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values()):
        unknown = set(params) - {p.name for p in accepted}
        if unknown:
            raise ConfigError(
                f"{group} plugin {name!r} has no parameter(s) {choices(unknown)}; "
                f"valid: {choices(p.name for p in accepted)}"
            )
    try:
        return cls(**params)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{group} plugin {name!r}: bad parameters: {exc}") from exc

"""Plugins through Python entry points: every built-in plugin registers like a third party's.

Groups: ``goc_framework.waypoint_solvers``, ``goc_framework.timing_solvers``,
``goc_framework.horizon_solvers``, ``goc_framework.perception``, ``goc_framework.segmenters``,
``goc_framework.tasks``, ``goc_framework.envs``, ``goc_framework.planners``,
``goc_framework.viz``. Discovery reads metadata only; a plugin's module is imported when
the plugin is first used. A plugin declares the framework releases it supports in its
distribution's dependency on ``goc-framework`` (``goc-framework>=0.2,<0.3``); one built for
another release is refused by name before its module is imported (:func:`incompatibility`).
"""

from __future__ import annotations

import inspect
from importlib.metadata import (
    Distribution,
    EntryPoint,
    PackageNotFoundError,
    distribution,
    entry_points,
)
from typing import Any

from packaging.requirements import InvalidRequirement, Requirement
from packaging.utils import canonicalize_name

from goc_framework.errors import ConfigError, ParameterError, PluginError, choices
from goc_framework.version import __version__

FRAMEWORK = "goc-framework"
"""The distribution a plugin's dependency range names."""

GROUPS = {
    "waypoint": "goc_framework.waypoint_solvers",
    "timing": "goc_framework.timing_solvers",
    "horizon": "goc_framework.horizon_solvers",
    "perception": "goc_framework.perception",
    "segmenter": "goc_framework.segmenters",
    "tasks": "goc_framework.tasks",
    "env": "goc_framework.envs",
    "planner": "goc_framework.planners",
    "viz": "goc_framework.viz",
}
"""Short slot name -> entry-point group."""

PROVIDED_BY = {
    **{("env", n): f"goc-{n}" for n in ("kinematic", "maniskill", "ros2")},
    ("env", "replay"): "goc-bag",
    ("perception", "replay"): "goc-bag",
    ("planner", "rekep"): "goc-rekep",
    ("viz", "rerun"): "goc-rerun",
    **{("waypoint", n): "goc-solvers" for n in ("slsqp", "sqp", "ipopt")},
    **{("timing", n): "goc-solvers" for n in ("varpro", "sqp", "toppra")},
    **{("horizon", n): "goc-solvers" for n in ("piqp", "clarabel", "cvxpy")},
    ("waypoint", "auglag"): "goc-example-plugin",
}
"""(slot, name) -> the distribution of this project that registers that plugin, named in
the error for a plugin that is not installed (:func:`not_installed`)."""
CHECKOUT_PATHS = {"goc-example-plugin": "examples/third_party_plugin"}
"""A distribution's folder in a checkout of this project, where not ``plugins/goc_NAME``."""


def not_installed(group: str, name: str) -> str | None:
    """How to install the distribution that provides plugin ``name`` of ``group``.

    Args:
        group: The registry group (``env``, ``viz``, ``waypoint``, ...).
        name: The plugin's name.

    Returns:
        ``None`` for a name that is not one of this project's plugins (:data:`PROVIDED_BY`),
        else ``provided by the goc-rerun distribution, which is not installed: pip install
        goc-rerun, or from a checkout pip install -c constraints.txt -e plugins/goc_rerun``
        (the example plugin: only from a checkout); when the distribution is installed but
        does not register it, to reinstall it.
    """
    dist = PROVIDED_BY.get((group, name))
    if dist is None:
        return None
    path = CHECKOUT_PATHS.get(dist, f"plugins/{dist.replace('-', '_')}")
    from_checkout = f"pip install -c constraints.txt -e {path}"
    try:
        distribution(dist)
    except PackageNotFoundError:
        how = (
            from_checkout
            if dist in CHECKOUT_PATHS
            else f"pip install {dist}, or from a checkout {from_checkout}"
        )
        return f"provided by the {dist} distribution, which is not installed: {how}"
    return (
        f"provided by the {dist} distribution, installed without it: reinstall it, {from_checkout}"
    )


def incompatibility(dist: Distribution | None, version: str = __version__) -> str | None:
    """Why a plugin's distribution cannot run on this framework release, or ``None``.

    Args:
        dist: The distribution that registers the plugin (``None``: not known, accepted).
        version: The framework's version (this release's by default).

    Returns:
        ``goc-old-plugin 1.0 requires goc-framework<0.2; this is goc-framework 0.2.0`` when
        the distribution's requirement on :data:`FRAMEWORK` (markers evaluated without
        extras) does not admit ``version``; ``None`` when it does, or names no range.
    """
    if dist is None or canonicalize_name(dist.name) == FRAMEWORK:
        return None
    for line in dist.requires or ():
        try:
            req = Requirement(line)
        except InvalidRequirement:
            continue
        if canonicalize_name(req.name) != FRAMEWORK:
            continue
        if req.marker is not None and not req.marker.evaluate({"extra": ""}):
            continue
        if not req.specifier.contains(version, prereleases=True):
            return (
                f"{dist.name} {dist.version} requires {FRAMEWORK}{req.specifier}; "
                f"this is {FRAMEWORK} {version}"
            )
    return None


def load_entry_point(ep: EntryPoint) -> Any:
    """Import what ``ep`` names, after checking its distribution supports this release.

    Raises:
        PluginError: The distribution was built for another framework release.
        Exception: Whatever the plugin's import raises.
    """
    reason = incompatibility(ep.dist)
    if reason:
        raise PluginError(f"built for another framework release: {reason}")
    return ep.load()


def available(group: str) -> dict[str, EntryPoint]:
    """Registered plugins of a group by name (no import)."""
    return {ep.name: ep for ep in entry_points(group=GROUPS.get(group, group))}


def load(group: str, name: str) -> Any:
    """Import and return the object a plugin's entry point names.

    Raises:
        PluginError: Unknown name (the message lists the installed ones and, for a plugin of
            this project's distributions, which one to install) or a failing import.
    """
    eps = available(group)
    if name not in eps:
        hint = not_installed(group, name)
        hint = f", {hint}" if hint else ""
        raise PluginError(f"unknown {group} plugin {name!r}{hint}; installed: {choices(eps)}")
    try:
        return load_entry_point(eps[name])
    except Exception as exc:  # a broken plugin must not break the others
        raise PluginError(
            f"{group} plugin {name!r} ({eps[name].value}) fails to load: {exc}"
        ) from exc


def create(group: str, name: str, /, *, config_key: str | None = None, **params: Any) -> Any:
    """Instantiate a plugin class with keyword parameters.

    Args:
        group: The registry group (``waypoint``, ``env``, ...).
        name: The plugin's name.
        config_key: Where the plugin's parameters are in the run's config
            (``solver.waypoint``, ``planner``): error messages name the full key
            (``solver.waypoint.max_iter``). ``None`` (a plugin built in code): they name the
            group and plugin instead. (A plugin cannot take a parameter of this name.)
        **params: The constructor's keyword arguments.

    Returns:
        The plugin instance.

    Raises:
        PluginError: Unknown name (the message lists the installed ones) or a failing import.
        ConfigError: A parameter the plugin does not take (the message lists valid ones), or
            a value it cannot use (naming the parameter's key when the plugin raises a
            :class:`~goc_framework.errors.ParameterError`).
    """
    where = f"{config_key}: " if config_key else ""
    try:
        cls = load(group, name)
    except PluginError as exc:
        raise PluginError(f"{config_key}.name: {exc}" if config_key else str(exc)) from exc
    sig = inspect.signature(cls)
    accepted = [p for p in sig.parameters.values() if p.kind is not p.VAR_KEYWORD]
    if not any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values()):
        unknown = set(params) - {p.name for p in accepted}
        if unknown:
            raise ConfigError(
                f"{where}{group} plugin {name!r} has no parameter(s) {choices(unknown)}; "
                f"valid: {choices(p.name for p in accepted)}"
            )
    try:
        return cls(**params)
    except ConfigError as exc:
        raise _named(exc, config_key, f"{group} plugin {name!r}") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}{group} plugin {name!r}: bad parameters: {exc}") from exc


def _named(exc: ConfigError, config_key: str | None, plugin: str) -> ConfigError:
    """A plugin's :class:`ConfigError`, its parameter named under ``config_key``.

    An error that names one parameter relative to its plugin (a
    :class:`~goc_framework.errors.ParameterError`) gets the full key
    (``solver.waypoint.max_iter``), or the plugin's name without a key; any other is the
    plugin's own message, unchanged.
    """
    if not isinstance(exc, ParameterError):
        return exc
    return exc.under(config_key) if config_key else ConfigError(f"{plugin}: {exc}")

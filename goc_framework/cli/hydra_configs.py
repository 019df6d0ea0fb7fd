"""Hydra config groups fed by the plugin registry.

Every registered plugin becomes a Hydra option of its group: ``solver/waypoint=NAME``,
``solver/timing=NAME``, ``solver/horizon=NAME``, ``env=NAME``, ``perception=NAME``,
``planner=NAME``, ``viz=NAME``. Its node is ``{name: NAME, **defaults}`` with the defaults
of the plugin class's constructor (or its ``default_config()`` classmethod), so every constructor
argument is overridable without ``+`` (``solver.horizon.eps_abs=1e-6``). A YAML file of
the same name in a config directory on Hydra's search path (``conf/`` or a third party's
package, see :mod:`hydra_plugins.goc_framework.searchpath`) takes precedence.
"""

from __future__ import annotations

import inspect
import logging
from importlib import resources
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigNode, ConfigStore
from omegaconf import OmegaConf

from goc_framework import registry

log = logging.getLogger(__name__)

CONFIG_GROUPS = {
    "solver/waypoint": "waypoint",
    "solver/timing": "timing",
    "solver/horizon": "horizon",
    "env": "env",
    "perception": "perception",
    "planner": "planner",
    "viz": "viz",
}
"""Hydra config group -> registry group."""


def plugin_defaults(cls: Any) -> dict[str, Any]:
    """Constructor defaults of a plugin class, as plain config values.

    Uses ``cls.default_config()`` when the class defines it; otherwise every keyword
    parameter with a default (tuples become lists).
    """
    if hasattr(cls, "default_config"):
        return dict(cls.default_config())
    out: dict[str, Any] = {}
    for p in inspect.signature(cls).parameters.values():
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD) or p.default is p.empty:
            continue
        out[p.name] = _plain(p.default)
    return out


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, int | float | str | bool | list | dict) or value is None:
        return value
    return str(value)


def yaml_config_names(conf_dirs: list[Path], found: Any = None) -> set[str]:
    """``"group/name"`` of every YAML config in ``conf_dirs`` and registered config packages.

    Args:
        conf_dirs: Primary config directories.
        found: ``importlib.metadata.entry_points()`` when the caller has it (one scan of
            the installed distributions, ~10 ms, instead of one per group).
    """
    roots: list[Any] = list(conf_dirs)
    found = entry_points() if found is None else found
    for ep in found.select(group="goc_framework.configs"):
        try:
            roots.append(resources.files(ep.value))
        except (ModuleNotFoundError, TypeError) as exc:
            log.warning("config package %r (%s) not found: %s", ep.name, ep.value, exc)
    names = set()
    for root in roots:
        for group in CONFIG_GROUPS:
            node = root.joinpath(*group.split("/"))
            if node.is_dir():
                names |= {
                    f"{group}/{f.name[:-5]}" for f in node.iterdir() if f.name.endswith(".yaml")
                }
    return names


def register_plugin_configs(conf_dirs: list[Path] | None = None, lazy: bool = False) -> list[str]:
    """Store one Hydra node per registered plugin that has no YAML config of its own.

    Args:
        conf_dirs: Primary config directories (their YAML files take precedence).
        lazy: Import a plugin only when Hydra composes its node (``env=maniskill``), not
            here (:class:`PluginNode`): ``goc run`` then imports the plugins it runs, not
            every installed one (ManiSkill's world imports torch: about 0.8 s). Hydra lists
            the option either way. A plugin that fails to load gets a node with only its
            ``name`` (a warning says why), so the run fails building it, with the
            registry's message naming the plugin and its error.

    Returns:
        The plugins that failed to load (reported as warnings, never fatal); with ``lazy``
        none is loaded here, so none is listed.
    """
    store = ConfigStore.instance()
    found = entry_points()  # scanned once: every `goc run` registers the configs
    has_yaml = yaml_config_names(conf_dirs or [], found)
    broken = []
    for group, slot in CONFIG_GROUPS.items():
        by_name = {ep.name: ep for ep in found.select(group=registry.GROUPS[slot])}
        for name, ep in by_name.items():  # as registry.available(slot) lists them
            if f"{group}/{name}" in has_yaml:
                continue
            if lazy:
                _store_lazily(store, group, slot, name)
                continue
            try:
                defaults = plugin_defaults(registry.load_entry_point(ep))
            except Exception as exc:  # a broken plugin must not break the others
                log.warning("%s plugin %r (%s) fails to load: %s", slot, name, ep.value, exc)
                broken.append(f"{slot}/{name}")
                continue
            store.store(group=group, name=name, node={"name": name, **defaults})
    return broken


class PluginNode(ConfigNode):
    """A plugin's node in Hydra's config store, made when Hydra first loads it.

    Hydra reads ``node`` only for an option it composes; until then the plugin is not
    imported. It holds names only, so it pickles (Hydra's joblib and Ray launchers send
    the config store to their workers).
    """

    def __init__(self, group: str, slot: str, name: str) -> None:
        self.name, self.group, self.package, self.provider = f"{name}.yaml", group, None, None
        self.slot, self.plugin = slot, name
        self.made: dict[str, Any] = {}  # shared by the copies Hydra's store makes

    def __getattr__(self, attr: str) -> Any:
        """``node``: ``{name: NAME, **defaults}`` (imports the plugin, once)."""
        made = self.__dict__.get("made")
        if attr != "node" or made is None:
            raise AttributeError(attr)
        if "node" not in made:
            try:
                defaults = plugin_defaults(registry.load(self.slot, self.plugin))
            except Exception as exc:  # a broken plugin must not break the others
                log.warning("%s", exc)
                defaults = {}
            made["node"] = OmegaConf.structured({"name": self.plugin, **defaults})
        return made["node"]


def _store_lazily(store: ConfigStore, group: str, slot: str, name: str) -> None:
    """Put a :class:`PluginNode` where ``store.store(group=group, name=name)`` puts a node."""
    folder = store.repo
    for part in group.split("/"):
        folder = folder.setdefault(part, {})
    folder[f"{name}.yaml"] = PluginNode(group, slot, name)

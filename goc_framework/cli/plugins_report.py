"""``goc plugins``: every registered plugin by group, with its distribution and whether it loads."""

from __future__ import annotations

from typing import Any

from goc_framework import registry
from goc_framework.cli.commands import GROUP as COMMANDS_GROUP

CONFIGS_GROUP = "goc_framework.configs"
"""Packages of YAML configs put on Hydra's search path (``hydra_plugins/goc_framework``)."""


def plugin_table() -> dict[str, list[dict[str, Any]]]:
    """``{group: [{"name", "distribution", "version", "loads", "error"}]}`` for every group.

    The groups are the registry's, ``goc_framework.configs`` (config packages: "loads"
    means the package imports, as Hydra imports it to read its YAML files) and
    ``goc_framework.commands`` (plugin sub-commands). A plugin of a distribution built for
    another framework release does not load, with that reason
    (:func:`~goc_framework.registry.incompatibility`).
    """
    table: dict[str, list[dict[str, Any]]] = {}
    for group in (*registry.GROUPS.values(), CONFIGS_GROUP, COMMANDS_GROUP):
        rows = []
        for name, ep in sorted(registry.available(group).items()):
            dist = ep.dist
            try:
                registry.load_entry_point(ep)
                loads, error = True, None
            except Exception as exc:  # reported, never fatal
                loads, error = False, f"{type(exc).__name__}: {exc}"
            rows.append(
                {
                    "name": name,
                    "distribution": dist.name if dist else None,
                    "version": dist.version if dist else None,
                    "loads": loads,
                    "error": error,
                }
            )
        table[group] = rows
    return table


def render(table: dict[str, list[dict[str, Any]]]) -> str:
    """The table as text, one block per group."""
    lines = []
    for group, rows in table.items():
        lines.append(f"{group}:")
        if not rows:
            lines.append("  (none)")
        for r in rows:
            status = "ok" if r["loads"] else f"FAILS: {r['error']}"
            version = r["version"] or "?"
            lines.append(f"  {r['name']:<16} {r['distribution']} {version:<10} {status}")
    return "\n".join(lines) + "\n"

"""Adds every package registered under ``goc_framework.configs`` to Hydra's search path.

A third-party package ships YAML configs (e.g. ``mypkg/conf/solver/waypoint/mine.yaml``)
and registers ``[project.entry-points."goc_framework.configs"] mypkg = "mypkg.conf"``.
"""

from __future__ import annotations

from importlib.metadata import entry_points

from hydra.core.config_search_path import ConfigSearchPath
from hydra.plugins.search_path_plugin import SearchPathPlugin


class GocSearchPathPlugin(SearchPathPlugin):
    """Appends ``pkg://<value>`` for each ``goc_framework.configs`` entry point."""

    def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
        """Append the registered config packages (no import happens here)."""
        for ep in entry_points(group="goc_framework.configs"):
            search_path.append(provider=f"goc-{ep.name}", path=f"pkg://{ep.value}")

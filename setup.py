"""Builds the top-level conf/ and tasks/ into the goc_framework package of a wheel.

Everything else is in pyproject.toml. A plain package layout keeps ``pip install -e .`` a
path entry (Hydra finds ``hydra_plugins.goc_framework`` by walking package paths, which an
import-hook editable install would hide); the copy happens in non-editable builds only.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

SHIPPED = ("conf", "tasks")
"""Top-level folders that ship inside the package."""


class BuildWithShipped(build_py):
    """``build_py`` that also copies :data:`SHIPPED` into ``goc_framework/`` of the build."""

    def run(self) -> None:
        """Build the packages, then add the shipped folders (not in editable mode)."""
        super().run()
        if getattr(self, "editable_mode", False):
            return
        for name in SHIPPED:
            source = Path(__file__).resolve().parent / name
            shutil.copytree(
                source, Path(self.build_lib) / "goc_framework" / name, dirs_exist_ok=True
            )


setup(cmdclass={"build_py": BuildWithShipped})

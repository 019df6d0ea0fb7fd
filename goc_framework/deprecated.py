"""The import paths of goc-framework 0.1.0 that moved, kept working through 0.2.x with a warning.

0.1.0 had a flat package (``goc_framework.slots``, ``goc_framework.world``,
``goc_framework.problems.waypoint``, ...); 0.2.0 groups the modules by role and gives plugins
one public module, :mod:`goc_framework.api`. A finder on ``sys.meta_path`` answers an import
of a 0.1.0 path in :data:`MOVED` with an alias module: importing it warns once
(``DeprecationWarning``, naming the new places), and each name is looked up in the new
modules, in order, on first use. The aliases go in 0.3.0.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import types
import warnings
from collections.abc import Sequence
from typing import Any

REMOVED_IN = "0.3.0"
"""The release that drops the aliases."""

_API = "goc_framework.api"
_P = "goc_framework.planning"
_X = "goc_framework.experiments"

MOVED: dict[str, tuple[str, ...]] = {
    "goc_framework.approach": (f"{_P}.approach", f"{_P}.agent_rows"),
    "goc_framework.assignment": (f"{_P}.assignment.search", f"{_P}.assignment.candidates"),
    "goc_framework.assignment_cost": (f"{_P}.assignment.cost_model",),
    "goc_framework.bench": (f"{_X}.bench",),
    "goc_framework.compare": (f"{_X}.compare",),
    "goc_framework.constraints": ("goc_framework.model.constraints",),
    "goc_framework.constraints.base": ("goc_framework.model.constraints.base",),
    "goc_framework.constraints.primitives": ("goc_framework.model.constraints.primitives",),
    "goc_framework.cycle": (
        "goc_framework.mpc.cycle",
        "goc_framework.mpc.options",
        "goc_framework.interfaces.planner",
        f"{_P}.agent_rows",
        "goc_framework.mpc.progression",
    ),
    "goc_framework.episode": (f"{_X}.episode", "goc_framework.interfaces.events"),
    "goc_framework.generators": ("goc_framework.model.generators",),
    "goc_framework.geometry": ("goc_framework.model.geometry",),
    "goc_framework.graph": ("goc_framework.model.graph",),
    "goc_framework.graph_figure": (f"{_X}.graph_figure",),
    "goc_framework.hydra_configs": ("goc_framework.cli.hydra_configs",),
    "goc_framework.jobs": (f"{_X}.jobs",),
    "goc_framework.klt": ("goc_framework.perception.klt",),
    "goc_framework.metrics": (f"{_X}.metrics",),
    "goc_framework.observed": (f"{_P}.observed",),
    "goc_framework.paper_results": (f"{_X}.paper_results",),
    "goc_framework.planner": ("goc_framework.interfaces.planner", "goc_framework.mpc.planner"),
    "goc_framework.plots": (f"{_X}.plots",),
    "goc_framework.plugins_report": ("goc_framework.cli.plugins_report",),
    "goc_framework.problems": (f"{_P}.problems",),
    "goc_framework.problems.clearance": (f"{_P}.problems.clearance",),
    "goc_framework.problems.horizon": (f"{_P}.problems.horizon",),
    "goc_framework.problems.timing": (f"{_P}.problems.timing",),
    "goc_framework.problems.waypoint": (f"{_P}.problems.waypoint",),
    "goc_framework.progress": (f"{_X}.progress",),
    "goc_framework.recording": (f"{_X}.recording",),
    "goc_framework.relocation": ("goc_framework.worlds.relocation",),
    "goc_framework.report": (f"{_X}.report",),
    "goc_framework.run": (f"{_X}.run",),
    "goc_framework.scene": ("goc_framework.model.scene",),
    "goc_framework.slots": (f"{_P}.slots",),
    "goc_framework.splines": (f"{_P}.splines",),
    "goc_framework.sweep": (f"{_X}.sweep",),
    "goc_framework.task_file": ("goc_framework.model.task_file",),
    "goc_framework.traversal": (f"{_P}.traversal",),
    "goc_framework.vision": ("goc_framework.perception.rgbd",),
    "goc_framework.world": ("goc_framework.interfaces.world",),
}
"""0.1.0 module path -> the modules its names live in now, searched in order."""

PACKAGES = frozenset({"goc_framework.constraints", "goc_framework.problems"})
"""The 0.1.0 paths that were packages (their submodules are in :data:`MOVED` too)."""

PERCEPTION_0_1: dict[str, str] = {
    "Perception": "goc_framework.interfaces.perception",
    "GroundTruth": "goc_framework.perception.sources",
    "Degraded": "goc_framework.perception.sources",
}
"""The names of 0.1.0's ``goc_framework.perception`` module, which is now a package."""


def message(old: str, new: Sequence[str]) -> str:
    """The warning for an import of the moved module ``old``.

    It names :mod:`goc_framework.api` when that exports any of the names ``old`` had.
    """
    api = importlib.import_module(_API)
    homes = list(new)
    if any(_defines(importlib.import_module(n), api.__all__) for n in new):
        homes.insert(0, f"{_API} (the plugin API)")
    return (
        f"{old} moved in goc-framework 0.2.0 and this alias goes in {REMOVED_IN}: "
        f"import its names from {' or '.join(homes)}"
    )


def _defines(module: types.ModuleType, names: Sequence[str]) -> bool:
    """Whether ``module`` defines (not just imports) a class or function of ``names``."""
    return any(
        getattr(getattr(module, n, None), "__module__", None) == module.__name__ for n in names
    )


def warn(text: str, skip: int = 0) -> None:
    """Warn ``text`` as a :class:`DeprecationWarning` at the frame that imports.

    Args:
        text: The warning.
        skip: Frames to pass over above the caller, besides the import system's.
    """
    level, frame = 2 + skip, sys._getframe(1 + skip)
    while frame is not None and _machinery(frame.f_code.co_filename):
        level += not _bootstrap(frame.f_code.co_filename)
        frame = frame.f_back  # type: ignore[assignment]
    warnings.warn(text, DeprecationWarning, stacklevel=level)


def _bootstrap(filename: str) -> bool:
    """Whether :func:`warnings.warn` passes over a frame of this file by itself."""
    return "importlib" in filename and "_bootstrap" in filename


def _machinery(filename: str) -> bool:
    """Whether a frame's file is the import system or this module."""
    return _bootstrap(filename) or filename in (__file__, importlib.__file__)


class MovedModule(types.ModuleType):
    """An alias of a 0.1.0 module: its names are looked up in the new modules on first use.

    An alias of a module warns when it is imported; an alias of a package warns at the
    first name taken from it (importing one of its submodules imports it too, and that
    submodule's alias warns).
    """

    def __init__(self, name: str, targets: tuple[str, ...]) -> None:
        super().__init__(name, f"Deprecated alias of 0.1.0's {name}.")
        self.__targets = targets
        self.__quiet = name in PACKAGES

    def __getattr__(self, attr: str) -> Any:
        if attr.startswith("__"):
            raise AttributeError(attr)
        if self.__quiet:
            self.__quiet = False
            warn(message(self.__name__, self.__targets))
        for target in self.__targets:
            module = importlib.import_module(target)
            if hasattr(module, attr):
                value = getattr(module, attr)
                setattr(self, attr, value)
                return value
        raise AttributeError(
            f"{self.__name__} (moved in 0.2.0) has no name {attr!r}; it lived in 0.1.0 and "
            f"is not in {', '.join(self.__targets)}: see CHANGELOG.md"
        )

    def __dir__(self) -> list[str]:
        names: set[str] = set()
        for target in self.__targets:
            names.update(n for n in dir(importlib.import_module(target)) if not n.startswith("_"))
        return sorted(names)


class MovedFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds and loads the aliases of :data:`MOVED` (and nothing else)."""

    def find_spec(
        self,
        fullname: str,
        path: Sequence[str] | None,
        target: types.ModuleType | None = None,
    ) -> importlib.machinery.ModuleSpec | None:
        """A spec for a moved 0.1.0 path, else ``None`` (the normal finders go on)."""
        if fullname not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(
            fullname, self, is_package=fullname in PACKAGES
        )

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType:
        """The alias module, after one warning."""
        targets = MOVED[spec.name]
        if spec.name not in PACKAGES:
            warn(message(spec.name, targets))
        module = MovedModule(spec.name, targets)
        if spec.name in PACKAGES:
            module.__path__ = []
        return module

    def exec_module(self, module: types.ModuleType) -> None:
        """Nothing to run: the alias resolves its names on use."""


def install() -> None:
    """Put the finder first on ``sys.meta_path`` (once per process)."""
    if not any(isinstance(f, MovedFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, MovedFinder())

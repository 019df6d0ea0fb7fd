"""goc-framework: Graph-of-Constraints MPC for reactive multi-agent task and motion planning.

The public names are imported lazily, so that ``goc`` can pin BLAS threads before numpy
loads. A plugin imports from :mod:`goc_framework.api`; the import paths of 0.1.0 still work
through 0.2.x with a ``DeprecationWarning`` (:mod:`goc_framework.deprecated`).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from goc_framework import deprecated
from goc_framework.version import __version__ as __version__

if TYPE_CHECKING:
    from goc_framework.errors import GocError, TaskFileError
    from goc_framework.model.graph import TaskGraph
    from goc_framework.model.task_file import load_task
    from goc_framework.planning.traversal import AgentPaths, agent_paths

_EXPORTS = {
    "AgentPaths": "goc_framework.planning.traversal",
    "agent_paths": "goc_framework.planning.traversal",
    "GocError": "goc_framework.errors",
    "TaskFileError": "goc_framework.errors",
    "TaskGraph": "goc_framework.model.graph",
    "load_task": "goc_framework.model.task_file",
}

__all__ = ["AgentPaths", "GocError", "TaskFileError", "TaskGraph", "agent_paths", "load_task"]
deprecated.install()


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'goc_framework' has no attribute {name!r}")

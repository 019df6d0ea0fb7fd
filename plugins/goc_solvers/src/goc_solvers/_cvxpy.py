"""Importing the optional cvxpy dependency, shared by the cvxpy-based backends."""

from __future__ import annotations

from typing import Any

from goc_framework.errors import PluginError


def import_cvxpy(missing: str) -> Any:
    """Import cvxpy on first use.

    Args:
        missing: The :class:`~goc_framework.errors.PluginError` message if it is absent
            (naming the backend and the ``pip install`` that adds it).

    Returns:
        The ``cvxpy`` module.
    """
    try:
        import cvxpy
    except ImportError as error:
        raise PluginError(missing) from error
    return cvxpy

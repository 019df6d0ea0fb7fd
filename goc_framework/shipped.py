"""Where the shipped Hydra configs (``conf/``) and task files (``tasks/``) are.

In the repository they are top-level folders beside ``goc_framework/``; a wheel carries them
inside the package (``goc_framework/conf``, ``goc_framework/tasks``: the ``package-dir``
mapping in ``pyproject.toml``), so an installed goc-framework works from any directory.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

SHIPPED = ("conf", "tasks")
"""The folders shipped with the package."""


def shipped_dir(name: str) -> Path:
    """The folder ``name``: inside the installed package, else the checkout's top level.

    Args:
        name: ``conf`` or ``tasks``.

    Returns:
        The folder; the package's own path when neither exists (the caller's read then names
        that path).

    Raises:
        ValueError: ``name`` is not one of :data:`SHIPPED`.
    """
    if name not in SHIPPED:
        raise ValueError(f"no shipped folder {name!r}; valid: {', '.join(SHIPPED)}")
    packaged = Path(str(resources.files("goc_framework").joinpath(name)))
    checkout = Path(__file__).resolve().parents[1] / name
    if not packaged.is_dir() and checkout.is_dir():
        return checkout
    return packaged

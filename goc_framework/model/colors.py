"""Object colours: a named palette and ``[r, g, b]`` in ``[0, 1]``.

A task file gives ``scene.objects.NAME.color`` as a name of :data:`PALETTE` or as three
numbers in ``[0, 1]``; ``perception.colors`` gives the same for worlds whose scene is not
built from the task. Both worlds render an object in its colour, and the ``color``
segmenter looks for it. An object without one gets :data:`DEFAULT_ORDER`'s colour by its
place in ``scene.objects`` (cycled), as the worlds rendered them before colours existed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from numbers import Real
from typing import Any

import numpy as np

from goc_framework.errors import ConfigError, choices

PALETTE: dict[str, tuple[float, float, float]] = {
    "red": (0.85, 0.15, 0.15),
    "green": (0.15, 0.7, 0.2),
    "blue": (0.15, 0.3, 0.85),
    "yellow": (0.9, 0.75, 0.1),
    "purple": (0.6, 0.2, 0.7),
    "cyan": (0.1, 0.7, 0.75),
    "orange": (0.95, 0.5, 0.1),
    "grey": (0.5, 0.5, 0.5),
    "magenta": (0.85, 0.15, 0.6),
    "white": (0.92, 0.92, 0.92),
    "black": (0.08, 0.08, 0.08),
}
"""Colour name -> ``(r, g, b)`` in ``[0, 1]`` (the ManiSkill scene's colours, in its order)."""
DEFAULT_ORDER = ("red", "green", "blue", "yellow", "purple", "cyan", "orange", "grey")
"""Colours of objects without ``color``, in ``scene.objects`` order (cycled)."""


def parse_color(value: Any, where: str) -> tuple[float, float, float]:
    """A colour as ``(r, g, b)`` in ``[0, 1]``.

    Args:
        value: A name of :data:`PALETTE` or ``[r, g, b]`` with every entry in ``[0, 1]``.
        where: The key it came from (``scene.objects.red.color``), for error messages.

    Raises:
        ConfigError: Neither a palette name nor three numbers in ``[0, 1]`` (the message
            names ``where`` and lists the palette).
    """
    if isinstance(value, str):
        if value.lower() in PALETTE:
            return PALETTE[value.lower()]
        raise ConfigError(
            f"{where}: unknown colour {value[:40]!r}; valid: a name ({choices(PALETTE)}) "
            "or [r, g, b] in 0-1"
        )
    if isinstance(value, Sequence | np.ndarray) and len(value) == 3:
        ok = all(isinstance(v, Real) and not isinstance(v, bool) for v in value)
        rgb = np.asarray(value, float) if ok else np.full(3, np.nan)
        if ok and np.all(np.isfinite(rgb)) and np.all((rgb >= 0) & (rgb <= 1)):
            return (float(rgb[0]), float(rgb[1]), float(rgb[2]))
    raise ConfigError(
        f"{where}: a colour must be a name ({choices(PALETTE)}) or [r, g, b] with each in 0-1, "
        f"got {str(value)[:60]!r}"
    )


def default_color(index: int) -> tuple[float, float, float]:
    """The colour of the ``index``-th object of ``scene.objects`` that names none."""
    return PALETTE[DEFAULT_ORDER[index % len(DEFAULT_ORDER)]]


def scene_colors(objects: Mapping[str, Any]) -> dict[str, tuple[float, float, float]]:
    """Every object's colour in ``scene.objects``: its ``color`` or its default by place.

    Raises:
        ConfigError: A ``color`` that :func:`parse_color` refuses.
    """
    out = {}
    for i, (name, entry) in enumerate(objects.items()):
        raw = entry.get("color") if isinstance(entry, Mapping) else None
        where = f"scene.objects.{name}.color"
        out[str(name)] = default_color(i) if raw is None else parse_color(raw, where)
    return out


def nearest_name(rgb: Sequence[float]) -> str:
    """The palette name nearest ``rgb`` in ``[0, 1]`` (by hue where saturated)."""
    target = np.asarray(rgb, float)
    return min(PALETTE, key=lambda n: float(np.sum((np.asarray(PALETTE[n]) - target) ** 2)))


def describe_color(rgb: Sequence[float]) -> str:
    """``red (0.85, 0.15, 0.15)``, or ``[0.2, 0.4, 0.9] (near blue)`` off the palette."""
    name = nearest_name(rgb)
    triple = ", ".join(f"{float(v):.2f}" for v in rgb)
    if np.allclose(PALETTE[name], rgb, atol=1e-3):
        return f"{name} ({triple})"
    return f"[{triple}] (near {name})"

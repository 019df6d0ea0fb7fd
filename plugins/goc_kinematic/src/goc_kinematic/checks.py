"""Validation of the kinematic world's parameters and of the commands it receives."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from goc_framework.errors import ConfigError, GocError
from goc_framework.interfaces.world import Command


def number(name: str, value: Any, *, minimum: float | None = 0.0, strict: bool = True) -> float:
    """``value`` as a finite float, checked against ``minimum``.

    Args:
        name: Parameter name for the error message.
        value: The given value.
        minimum: Lower bound, or ``None`` for none.
        strict: Whether the bound itself is excluded.

    Returns:
        The value as a float.

    Raises:
        ConfigError: It is not a finite number or violates the bound.
    """
    if isinstance(value, bool):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(out):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    if minimum is not None and (out <= minimum if strict else out < minimum):
        relation = ">" if strict else ">="
        raise ConfigError(f"{name} must be {relation} {minimum}, got {value!r}")
    return out


def positive_vector(name: str, value: Any, length: int = 4) -> np.ndarray:
    """``value`` as ``length`` positive finite numbers; a ConfigError names ``name``."""
    if isinstance(value, str | bytes) or not isinstance(value, Iterable):
        raise ConfigError(f"{name} must be a list of {length} positive numbers, got {value!r}")
    items = list(value)
    if len(items) != length:
        raise ConfigError(f"{name} must have {length} entries (x, y, z, theta), got {value!r}")
    return np.array([number(f"{name}[{i}]", v) for i, v in enumerate(items)])


def _trajectory(name: str, value: Any, m: int) -> np.ndarray:
    """A command array as ``(H, M, 4)``; ``(M, 4)`` is read as ``H = 1``."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        kind = type(value).__name__
        raise GocError(f"command.{name} must be a numeric array, got {kind}") from exc
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[0] < 1 or arr.shape[1:] != (m, 4):
        raise GocError(
            f"command.{name} must have shape (H, {m}, 4) with H >= 1 (or ({m}, 4)), got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise GocError(f"command.{name} has non-finite entries")
    return arr


def command_targets(command: Command, m: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``(M, 4)`` configurations wanted at ``t + dt`` and the ``(M,)`` gripper states.

    Raises:
        GocError: A field of the command has the wrong shape or non-finite entries.
    """
    positions = _trajectory("positions", command.positions, m)
    if command.velocities is not None:
        _trajectory("velocities", command.velocities, m)
    close = np.asarray(command.gripper_close)
    if close.shape != (m,):
        raise GocError(f"command.gripper_close must have shape ({m},), got {close.shape}")
    return positions[0], close.astype(bool)

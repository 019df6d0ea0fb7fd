"""Validation of the kinematic world's parameters and of the commands it receives."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from goc_framework.errors import GocError, ParameterError
from goc_framework.interfaces.options import integer_param, real_param
from goc_framework.interfaces.world import Command

MAX_CAMERA_SIZE = 2048
"""Largest valid ``camera_size`` [px]."""
MAX_CLOTH_ITERATIONS = 100
"""Largest valid ``cloth_substeps`` and ``cloth_sweeps`` (the cloth's cost grows with both)."""


def number(
    name: str,
    value: Any,
    *,
    minimum: float | None = 0.0,
    strict: bool = True,
    bound: str | None = None,
) -> float:
    """``value`` as a finite float, checked against ``minimum``.

    Args:
        name: Parameter name for the error message.
        value: The given value (a number or a numeric string; not a bool).
        minimum: Lower bound, or ``None`` for none.
        strict: Whether the bound itself is excluded.
        bound: What ``minimum`` is, for the message (``table_height``); ``None``: its value.

    Returns:
        The value as a float.

    Raises:
        ParameterError: It is not a finite number or violates the bound (naming ``name``:
            :func:`goc_framework.registry.create` names it ``env.NAME``).
    """
    if bound is None or minimum is None:
        return real_param(name, value, low=minimum, strict=strict)
    out = real_param(name, value)
    if out <= minimum if strict else out < minimum:
        relation = ">" if strict else ">="
        raise ParameterError(
            name, f" must be a finite number {relation} {bound} ({minimum:g}), got {value!r}"
        )
    return out


def positive_vector(name: str, value: Any, length: int = 4) -> np.ndarray:
    """``value`` as ``length`` positive finite numbers.

    Raises:
        ParameterError: Naming ``name`` (or ``name[i]``, the entry that is not positive).
    """
    if isinstance(value, str | bytes) or not isinstance(value, Iterable):
        raise ParameterError(
            name, f" must be a list of {length} positive numbers (x, y, z, theta), got {value!r}"
        )
    items = list(value)
    if len(items) != length:
        raise ParameterError(
            name, f" must be a list of {length} positive numbers (x, y, z, theta), got {value!r}"
        )
    return np.array([number(f"{name}[{i}]", v) for i, v in enumerate(items)])


def cameras(value: Any) -> bool | None:
    """The ``cameras`` parameter: ``true``, ``false`` or ``null``.

    ``null`` is off here; ``goc run`` replaces it with whether the perception source reads
    camera frames.

    Raises:
        ParameterError: Anything else.
    """
    if value is not None and not isinstance(value, bool):
        raise ParameterError("cameras", f" must be true, false or null, got {value!r}")
    return value


def camera_count(value: Any, eyes: Iterable[str]) -> int:
    """The ``num_cameras`` parameter: 1 or 2 (``eyes`` names them).

    Raises:
        ParameterError: Anything else.
    """
    try:
        return integer_param("num_cameras", value, low=1, high=2)
    except ParameterError:
        detail = f" must be 1 or 2 ({', '.join(eyes)}), got {value!r}"
        raise ParameterError("num_cameras", detail) from None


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

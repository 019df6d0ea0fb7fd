"""Checks shared by planners' option dataclasses: each names the offending option and its value.

A planner's options are a frozen dataclass whose ``__post_init__`` calls :func:`check_options`
with the names of its fields by kind, so that every planner rejects a bad value with the
same message shape (``planner.NAME must be ..., got VALUE``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from goc_framework.errors import ConfigError, choices


def check_options(
    options: Any,
    *,
    prefix: str = "planner",
    positive: Iterable[str] = (),
    nonnegative: Iterable[str] = (),
    counts: Iterable[str] = (),
    vectors: Mapping[str, int] | None = None,
    one_of: Mapping[str, Sequence[str]] | None = None,
) -> None:
    """Raise :class:`~goc_framework.errors.ConfigError` for the first option out of its range.

    Args:
        options: The options object (read with ``getattr``).
        prefix: Config key prefix in messages (``planner`` -> ``planner.cutoff``).
        positive: Options that must be ``> 0``.
        nonnegative: Options that must be ``>= 0``.
        counts: Integer options that must be at least 1.
        vectors: Options that must be sequences of this many positive numbers.
        one_of: Options that must be one of the listed strings.

    Raises:
        ConfigError: Naming the option, the rule and the value (or the valid choices).
    """
    for name, valid in (one_of or {}).items():
        value = getattr(options, name)
        if value not in valid:
            raise ConfigError(f"{prefix}.{name}={value!r}; valid: {choices(valid)}")
    for name in positive:
        if not float(getattr(options, name)) > 0:
            raise ConfigError(f"{prefix}.{name} must be positive, got {getattr(options, name)}")
    for name in nonnegative:
        if float(getattr(options, name)) < 0:
            raise ConfigError(f"{prefix}.{name} must be >= 0, got {getattr(options, name)}")
    for name in counts:
        if int(getattr(options, name)) < 1:
            raise ConfigError(f"{prefix}.{name} must be at least 1, got {getattr(options, name)}")
    for name, size in (vectors or {}).items():
        vec = getattr(options, name)
        if len(vec) != size or min(vec) <= 0:
            raise ConfigError(f"{prefix}.{name} must be {size} positive numbers, got {list(vec)}")

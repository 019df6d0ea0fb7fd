"""Checks of configured values, each naming the offending key and its value.

A planner's options are a frozen dataclass whose ``__post_init__`` calls :func:`check_options`
with the names of its fields by kind, so that every planner rejects a bad value with the
same message shape (``planner.NAME must be ..., got VALUE``).

A plugin's constructor checks its parameters with :func:`real_param`, :func:`integer_param`,
:func:`flag_param` and :func:`choice_param`: they raise a :class:`ParameterError` naming the
parameter as the plugin knows it (``max_iter must be an integer >= 1, got 0``), which
:func:`goc_framework.registry.create` turns into one naming the full config key
(``solver.waypoint.max_iter must be ...``).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from goc_framework.errors import ConfigError, ParameterError, choices


def _as_real(value: Any) -> float | None:
    """``value`` as a float: a number or a numeric string (never a bool); else ``None``."""
    if isinstance(value, bool):
        return None
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return None
    return None


def _as_integer(value: Any) -> int | None:
    """``value`` as an int: an integer, a whole float or an integer string; else ``None``."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        return int(value)
    real = _as_real(value)
    if real is None or not math.isfinite(real) or not real.is_integer():
        return None
    return int(real)


def _bound_text(low: float | None, high: float | None, strict: bool) -> str:
    """`` > 0``, `` >= 0``, `` in [0, 12]`` or nothing."""
    if low is not None and high is not None:
        return f" in [{low:g}, {high:g}]"
    if low is not None:
        return f" {'>' if strict else '>='} {low:g}"
    if high is not None:
        return f" <= {high:g}"
    return ""


def real_param(
    name: str,
    value: Any,
    *,
    low: float | None = None,
    strict: bool = False,
    finite: bool = True,
) -> float:
    """A numeric parameter as a float, checked against its range.

    Args:
        name: The parameter's name in messages.
        value: The configured value (a number or a numeric string; not a bool).
        low: Smallest valid value (``None``: unbounded).
        strict: ``value`` must be above ``low``, not equal to it.
        finite: Refuse infinities (NaN is always refused).

    Returns:
        The value as a float.

    Raises:
        ParameterError: ``NAME must be a finite number > 0, got VALUE`` and the like.
    """
    real = _as_real(value)
    bad = (
        real is None
        or math.isnan(real)
        or (finite and math.isinf(real))
        or (low is not None and (real < low or (strict and real == low)))
    )
    if bad or real is None:
        kind = "a finite number" if finite else "a number"
        bound = _bound_text(low, None, strict)
        raise ParameterError(name, f" must be {kind}{bound}, got {value!r}")
    return real


def integer_param(name: str, value: Any, *, low: int | None = 1, high: int | None = None) -> int:
    """An integer parameter (an iteration count, ...) as an int, checked against its range.

    Args:
        name: The parameter's name in messages.
        value: The configured value: an integer, a whole float (``1e3``) or an integer
            string; not a bool.
        low: Smallest valid value (``None``: unbounded).
        high: Largest valid value (``None``: unbounded).

    Returns:
        The value as an int.

    Raises:
        ParameterError: ``NAME must be an integer >= 1, got VALUE`` and the like.
    """
    integer = _as_integer(value)
    if (
        integer is None
        or (low is not None and integer < low)
        or (high is not None and integer > high)
    ):
        bound = _bound_text(low, high, strict=False)
        raise ParameterError(name, f" must be an integer{bound}, got {value!r}")
    return integer


def flag_param(name: str, value: Any) -> bool:
    """A boolean parameter.

    Raises:
        ParameterError: ``value`` is not ``true`` or ``false``.
    """
    if not isinstance(value, bool):
        raise ParameterError(name, f" must be true or false, got {value!r}")
    return value


def choice_param(name: str, value: Any, valid: Iterable[str]) -> str:
    """A parameter naming one of a few choices.

    Raises:
        ParameterError: ``NAME='VALUE'; valid: a, b``.
    """
    listed = list(valid)
    if not isinstance(value, str) or value not in listed:
        raise ParameterError(name, f"={value!r}; valid: {choices(listed)}")
    return value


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

    A dataclass's fields declared ``float``, ``int`` or ``bool`` must first hold a value
    of that type (a number, an integer, ``true``/``false``), whatever the lists say.

    Args:
        options: The options object (read with ``getattr``).
        prefix: Config key prefix in messages (``planner`` -> ``planner.cutoff``).
        positive: Options that must be finite and ``> 0``.
        nonnegative: Options that must be finite and ``>= 0``.
        counts: Integer options that must be at least 1.
        vectors: Options that must be sequences of this many positive finite numbers.
        one_of: Options that must be one of the listed strings.

    Raises:
        ConfigError: Naming the option, the rule and the value (or the valid choices).
    """
    _check_field_types(options, prefix)
    for name, valid in (one_of or {}).items():
        value = getattr(options, name)
        if value not in valid:
            raise ConfigError(f"{prefix}.{name}={value!r}; valid: {choices(valid)}")
    for name in positive:
        if not _finite(options, name, prefix) > 0:
            raise ConfigError(f"{prefix}.{name} must be positive, got {getattr(options, name)}")
    for name in nonnegative:
        if _finite(options, name, prefix) < 0:
            raise ConfigError(f"{prefix}.{name} must be >= 0, got {getattr(options, name)}")
    for name in counts:
        if _count(options, name, prefix) < 1:
            raise ConfigError(f"{prefix}.{name} must be at least 1, got {getattr(options, name)}")
    for name, size in (vectors or {}).items():
        _check_vector(options, name, size, prefix)


_FIELD_KINDS = frozenset({"float", "int", "bool"})
"""Declared field types :func:`check_options` checks (annotations as strings or types)."""


def _field_kind(annotation: Any) -> str | None:
    """``"float"``, ``"int"``, ``"bool"`` for such an annotation, else ``None``."""
    name = str(annotation if isinstance(annotation, str) else getattr(annotation, "__name__", ""))
    return name if name in _FIELD_KINDS else None


def _check_field_types(options: Any, prefix: str) -> None:
    """Each ``float``, ``int`` or ``bool`` field of a dataclass holds such a value."""
    if not dataclasses.is_dataclass(options):
        return
    for f in dataclasses.fields(options):
        kind = _field_kind(f.type)
        if kind == "float":
            _number(options, f.name, prefix)
        elif kind == "int":
            _count(options, f.name, prefix)
        elif kind == "bool" and not isinstance(getattr(options, f.name), bool):
            value = getattr(options, f.name)
            raise ConfigError(f"{prefix}.{f.name} must be true or false, got {value!r}")


def _is_number(value: Any) -> bool:
    """Whether ``value`` is a real number (not a bool, a string or NaN)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and value == value


def _number(options: Any, name: str, prefix: str) -> float:
    """The option ``name`` as a float; anything but a number is a :class:`ConfigError`."""
    value = getattr(options, name)
    if not _is_number(value):
        raise ConfigError(f"{prefix}.{name} must be a number, got {value!r}")
    return float(value)


def _finite(options: Any, name: str, prefix: str) -> float:
    """The option ``name`` as a finite float: an infinity is a :class:`ConfigError` too.

    A positive or non-negative option (a time, a distance, a weight) has no use for
    ``inf``: the planner's problems refuse it later, in the middle of an episode, without
    naming the key (``gap must be finite``).
    """
    value = _number(options, name, prefix)
    if not math.isfinite(value):
        raise ConfigError(f"{prefix}.{name} must be a finite number, got {getattr(options, name)}")
    return value


def _count(options: Any, name: str, prefix: str) -> int:
    """The option ``name`` as an int; anything but an integer is a :class:`ConfigError`."""
    value = getattr(options, name)
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ConfigError(f"{prefix}.{name} must be an integer, got {value!r}")
    return int(value)


def _check_vector(options: Any, name: str, size: int, prefix: str) -> None:
    """The option ``name`` is a sequence of ``size`` positive numbers."""
    vec = getattr(options, name)
    listed = isinstance(vec, Sequence) and not isinstance(vec, str)
    good = all(_is_number(v) and 0 < v < math.inf for v in vec) if listed else False
    if not (listed and len(vec) == size and good):
        raise ConfigError(
            f"{prefix}.{name} must be {size} positive numbers (finite), "
            f"got {list(vec) if listed else vec!r}"
        )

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

from goc_framework.errors import ConfigError, choices
from goc_framework.errors import ParameterError as ParameterError  # raised to plugins: re-exported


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
    """`` > 0``, `` >= 0``, `` in [0, 12]``, `` in (0, 1]`` or nothing."""
    if low is not None and high is not None:
        return f" in {'(' if strict else '['}{low:g}, {high:g}]"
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
    high: float | None = None,
    strict: bool = False,
    finite: bool = True,
) -> float:
    """A numeric parameter as a float, checked against its range.

    Args:
        name: The parameter's name in messages.
        value: The configured value (a number or a numeric string; not a bool).
        low: Smallest valid value (``None``: unbounded).
        high: Largest valid value (``None``: unbounded).
        strict: ``value`` must be above ``low``, not equal to it.
        finite: Refuse infinities (NaN is always refused).

    Returns:
        The value as a float.

    Raises:
        ParameterError: ``NAME must be a finite number > 0, got VALUE``, ``NAME must be a
            finite number in [0, 1], got VALUE`` and the like.
    """
    real = _as_real(value)
    bad = (
        real is None
        or math.isnan(real)
        or (finite and math.isinf(real))
        or (low is not None and (real < low or (strict and real == low)))
        or (high is not None and real > high)
    )
    if bad or real is None:
        kind = "a finite number" if finite else "a number"
        bound = _bound_text(low, high, strict)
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


def mapping_param(name: str, value: Any) -> dict[str, Any]:
    """A mapping-valued parameter as a dict with string keys (``None``: empty).

    Raises:
        ParameterError: ``value`` is not a mapping (naming ``name``).
    """
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ParameterError(name, f" must be a mapping, got {value!r}")
    return {str(k): v for k, v in value.items()}


def check_options(
    options: Any,
    *,
    prefix: str = "planner",
    positive: Iterable[str] = (),
    nonnegative: Iterable[str] = (),
    counts: Iterable[str] = (),
    vectors: Mapping[str, int] | None = None,
    one_of: Mapping[str, Sequence[str]] | None = None,
    finite: Iterable[str] = (),
    unit: Iterable[str] = (),
    nonnegative_or_inf: Iterable[str] = (),
    at_most: Mapping[str, float] | None = None,
    ordered: Iterable[tuple[str, str]] = (),
) -> None:
    """Raise :class:`~goc_framework.errors.ConfigError` for the first option out of its range.

    A dataclass's fields declared ``float``, ``int`` or ``bool`` must first hold a value
    of that type (a number, an integer, ``true``/``false``), whatever the lists say; the
    message of a value of the wrong type gives the option's range too
    (``planner.cutoff must be a number, got 'abc'; valid: a finite number > 0``).

    Args:
        options: The options object (read with ``getattr``).
        prefix: Config key prefix in messages (``planner`` -> ``planner.cutoff``).
        positive: Options that must be finite and ``> 0``.
        nonnegative: Options that must be finite and ``>= 0``.
        counts: Integer options that must be at least 1.
        vectors: Options that must be sequences of this many positive finite numbers.
        one_of: Options that must be one of the listed strings.
        finite: Options that must be finite numbers (of any sign).
        unit: Options that must be finite numbers in ``[0, 1]`` (fractions, shares).
        nonnegative_or_inf: Options that must be ``>= 0``, where ``inf`` means "no limit".
        at_most: Option -> its largest valid value (an option of the lists above; a count
            then reads ``must be an integer in [1, HIGH]``).
        ordered: Pairs ``(low, high)`` of options where ``low <= high`` must hold (checked
            after each option's own range).

    Raises:
        ConfigError: Naming the option (both, for a pair out of order), the rule and the
            value (or the valid choices).
    """
    positive, nonnegative, counts = list(positive), list(nonnegative), list(counts)
    finite, unit, unbounded = list(finite), list(unit), list(nonnegative_or_inf)
    highs = dict(at_most or {})
    rules = _rules(positive, nonnegative, counts, finite, unit, unbounded, highs)
    _check_field_types(options, prefix, rules)
    for name, valid in (one_of or {}).items():
        value = getattr(options, name)
        if value not in valid:
            raise ConfigError(f"{prefix}.{name}={value!r}; valid: {choices(valid)}")
    for name in positive:
        if not _finite(options, name, prefix, rules) > 0:
            raise ConfigError(f"{prefix}.{name} must be positive, got {getattr(options, name)}")
    for name in nonnegative:
        if _finite(options, name, prefix, rules) < 0:
            raise ConfigError(f"{prefix}.{name} must be >= 0, got {getattr(options, name)}")
    for name in finite:
        _finite(options, name, prefix, rules)
    for name in unit:
        if not 0.0 <= _finite(options, name, prefix, rules) <= 1.0:
            raise ConfigError(f"{prefix}.{name} must be in [0, 1], got {getattr(options, name)}")
    for name in unbounded:
        if not _number(options, name, prefix, rules) >= 0:
            raise ConfigError(
                f"{prefix}.{name} must be >= 0 (inf: no limit), got {getattr(options, name)}"
            )
    for name in counts:
        count = _count(options, name, prefix, rules)
        if name in highs and not 1 <= count <= highs[name]:
            raise ConfigError(f"{prefix}.{name} must be {rules[name]}, got {count}")
        if count < 1:
            raise ConfigError(f"{prefix}.{name} must be at least 1, got {getattr(options, name)}")
    for name, high in highs.items():
        if _number(options, name, prefix, rules) > high:
            raise ConfigError(
                f"{prefix}.{name} must be at most {high:g}, got {getattr(options, name)}"
            )
    for name, size in (vectors or {}).items():
        _check_vector(options, name, size, prefix)
    for first, second in ordered:
        if _number(options, first, prefix, rules) > _number(options, second, prefix, rules):
            raise ConfigError(
                f"{prefix}.{first} must be <= {prefix}.{second}, got "
                f"{first}={getattr(options, first)} and {second}={getattr(options, second)}"
            )


def _rules(
    positive: list[str],
    nonnegative: list[str],
    counts: list[str],
    finite: list[str],
    unit: list[str],
    unbounded: list[str],
    highs: Mapping[str, float],
) -> dict[str, str]:
    """Option -> what it takes, in words (``a finite number > 0``), for the messages."""
    rules = dict.fromkeys(positive, "a finite number > 0")
    rules.update(dict.fromkeys(nonnegative, "a finite number >= 0"))
    rules.update(dict.fromkeys(finite, "a finite number"))
    rules.update(dict.fromkeys(unit, "a number in [0, 1]"))
    rules.update(dict.fromkeys(unbounded, "a number >= 0 or inf (no limit)"))
    for name, high in highs.items():
        if name in rules:
            rules[name] += f" and <= {high:g}"
    for name in counts:
        rules[name] = f"an integer in [1, {highs[name]:g}]" if name in highs else "an integer >= 1"
    return rules


_FIELD_KINDS = frozenset({"float", "int", "bool"})
"""Declared field types :func:`check_options` checks (annotations as strings or types)."""


def _field_kind(annotation: Any) -> str | None:
    """``"float"``, ``"int"``, ``"bool"`` for such an annotation, else ``None``."""
    name = str(annotation if isinstance(annotation, str) else getattr(annotation, "__name__", ""))
    return name if name in _FIELD_KINDS else None


def _check_field_types(options: Any, prefix: str, rules: Mapping[str, str]) -> None:
    """Each ``float``, ``int`` or ``bool`` field of a dataclass holds such a value."""
    if not dataclasses.is_dataclass(options):
        return
    for f in dataclasses.fields(options):
        kind = _field_kind(f.type)
        if kind == "float":
            _number(options, f.name, prefix, rules)
        elif kind == "int":
            _count(options, f.name, prefix, rules)
        elif kind == "bool" and not isinstance(getattr(options, f.name), bool):
            value = getattr(options, f.name)
            raise ConfigError(f"{prefix}.{f.name} must be true or false, got {value!r}")


def _is_number(value: Any) -> bool:
    """Whether ``value`` is a real number (not a bool, a string or NaN)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and value == value


def _valid(name: str, rules: Mapping[str, str]) -> str:
    """``; valid: RULE`` for an option with a rule (more than finite), else nothing."""
    rule = rules.get(name, "a finite number")
    return "" if rule == "a finite number" else f"; valid: {rule}"


def _number(options: Any, name: str, prefix: str, rules: Mapping[str, str]) -> float:
    """The option ``name`` as a float; anything but a number is a :class:`ConfigError`."""
    value = getattr(options, name)
    if not _is_number(value):
        raise ConfigError(f"{prefix}.{name} must be a number, got {value!r}{_valid(name, rules)}")
    return float(value)


def _finite(options: Any, name: str, prefix: str, rules: Mapping[str, str]) -> float:
    """The option ``name`` as a finite float: an infinity is a :class:`ConfigError` too.

    A positive or non-negative option (a time, a distance, a weight) has no use for
    ``inf``: the planner's problems refuse it later, in the middle of an episode, without
    naming the key (``gap must be finite``).
    """
    value = _number(options, name, prefix, rules)
    if not math.isfinite(value):
        raise ConfigError(
            f"{prefix}.{name} must be a finite number, got {getattr(options, name)}"
            f"{_valid(name, rules)}"
        )
    return value


def _count(options: Any, name: str, prefix: str, rules: Mapping[str, str]) -> int:
    """The option ``name`` as an int; anything but an integer is a :class:`ConfigError`."""
    value = getattr(options, name)
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        valid = _valid(name, rules).replace("a finite number", "an integer")
        raise ConfigError(f"{prefix}.{name} must be an integer, got {value!r}{valid}")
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

"""How a suite gets the plugin it tests: a registered name or a factory, as a :class:`Backend`.

A backend registered under an entry point is loaded through the registry (an unknown name
or a failing import fails the test: a plugin's own CI must not pass without its plugin). A
constructor that raises :class:`~goc_framework.errors.PluginError` with a ``pip install``
hint (an optional dependency that is missing) skips the test with that hint; a backend
marked ``optional`` also skips on a :class:`~goc_framework.errors.ConfigError` (a variant
that needs a solver which is not installed).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import pytest

from goc_framework import registry
from goc_framework.errors import ConfigError, PluginError


@dataclass(frozen=True)
class Backend:
    """A plugin factory and the tolerances a suite holds it to.

    Attributes:
        name: Test id (``sqp-PIQP`` for a variant of ``sqp``).
        factory: Builds a fresh instance.
        entry: The registered name, when it is a registered plugin (suites check that the
            instance's ``name`` is it); ``None`` for a plugin built in code.
        optional: Skip (instead of fail) when the constructor raises a ``ConfigError``.
        atol: Tolerance on positions against a known answer (horizon suite) [m].
        rtol: Relative tolerance on objectives (horizon suite).
        feas: Tolerance on a solution's constraint violation (horizon suite).
        declared: What the plugin class declares of itself (the timing suite's
            ``objective``), read without instantiating it; ``None``: unknown.
    """

    name: str
    factory: Callable[[], Any] = field(repr=False)
    entry: str | None = None
    optional: bool = False
    atol: float = 1e-5
    rtol: float = 1e-6
    feas: float = 1e-6
    declared: str | None = None

    def make(self) -> Any:
        """A fresh instance; skips the test when an optional dependency is missing."""
        try:
            return self.factory()
        except PluginError as error:
            if "pip install" in str(error):
                pytest.skip(str(error))
            raise
        except ConfigError as error:
            if self.optional:
                pytest.skip(f"{self.name}: {error}")
            raise


def registered(
    slot: str, name: str, *, id: str | None = None, optional: bool = False, **params: Any
) -> Backend:
    """The backend registered as ``name`` in ``slot`` (``waypoint``, ``timing``, ...).

    Args:
        slot: The registry slot (:data:`goc_framework.registry.GROUPS`).
        name: The registered name.
        id: The test id (default ``name``).
        optional: Skip when the plugin is not registered or its constructor refuses
            ``params`` with a ``ConfigError`` (a variant needing what may not be installed).
            Otherwise an unknown name or a failing import fails the test.
        **params: Constructor keyword arguments.

    Returns:
        A :class:`Backend` whose factory loads the plugin when a test first needs it.
    """

    def factory() -> Any:
        try:
            cls = registry.load(slot, name)
        except PluginError as error:
            if optional:
                pytest.skip(f"{id or name}: {error}")
            pytest.fail(str(error), pytrace=False)
        return cls(**params)

    return Backend(id or name, factory, entry=name, optional=optional)


def built(factory: Callable[[], Any], name: str | None = None) -> Backend:
    """A backend built in code (not registered), with test id ``name`` (default ``custom``)."""
    return Backend(name or "custom", factory)


def installed(slot: str) -> list[str]:
    """The names registered in ``slot``, sorted (a new backend is covered by installing it)."""
    return sorted(registry.available(slot))


def resolve(
    slot: str,
    names: Iterable[str | Backend],
    factory: Callable[[], Any] | None,
    params: dict[str, Any],
) -> list[Backend]:
    """The backends a suite runs: registered names, ready backends and a factory.

    Raises:
        ValueError: Nothing to test, or ``params`` given with more than one backend.
    """
    out: list[Backend] = []
    for item in names:
        out.append(item if isinstance(item, Backend) else registered(slot, item, **params))
    if factory is not None:
        out.append(built(factory))
    if not out:
        raise ValueError(f"a {slot} suite needs a registered name, a Backend or a factory")
    if params and len(out) > 1:
        raise ValueError("constructor parameters go with exactly one registered name")
    return out


def params_of(backends: Iterable[Backend]) -> list[Any]:
    """``pytest.param`` of each backend, with its name as the id."""
    return [pytest.param(b, id=b.name) for b in backends]

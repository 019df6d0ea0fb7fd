"""The pytest class a suite factory returns: its checks, parametrised over the plugins."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import pytest

from goc_framework.testing.backends import Backend, params_of


def suite_class(
    name: str,
    bases: tuple[type, ...],
    backends: list[Backend],
    indirect: Mapping[str, list[Backend]] | None = None,
) -> type:
    """A test class with the checks of ``bases``, its ``backend`` argument over ``backends``.

    Args:
        name: The class name (a test module binds it to a ``Test*`` name to collect it).
        bases: The classes holding the checks (their ``test_*`` methods).
        backends: The plugins every check that takes ``backend`` runs on (one test per
            backend, its id the backend's name; class-scoped, so class-scoped fixtures such
            as a world may depend on it).
        indirect: Fixture name -> the backends it is parametrised over (the fixture gets
            each as ``request.param``): checks that only some backends take.

    Returns:
        The class; pytest collects it under the name a module binds it to.
    """
    chosen = dict(indirect or {})

    def pytest_generate_tests(self: Any, metafunc: pytest.Metafunc) -> None:
        if "backend" in metafunc.fixturenames:
            metafunc.parametrize("backend", params_of(backends), scope="class")
        for fixture, subset in chosen.items():
            if fixture in metafunc.fixturenames:
                metafunc.parametrize(fixture, params_of(subset), indirect=True)

    attrs = {
        "pytest_generate_tests": pytest_generate_tests,
        "backends": tuple(backends),
        "__test__": True,
    }
    return type(name, bases, attrs)

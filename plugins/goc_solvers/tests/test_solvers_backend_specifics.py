"""goc-solvers' own backends: the cvxpy horizon backend's solver choice and DPP reuse, piqp's
in-place updates, and the optional dependencies of the timing backends.
"""

from __future__ import annotations

import importlib
import sys
from typing import Any

import numpy as np
import pytest

from goc_framework import registry
from goc_framework.errors import ConfigError, PluginError
from goc_framework.testing.horizon_problems import APART, make_problem, random_instance


@pytest.mark.parametrize(
    ("module", "cls", "dependency"),
    [
        ("goc_solvers.timing_sqp", "SqpTimingSolver", "cvxpy"),
        ("goc_solvers.timing_toppra", "ToppraTimingSolver", "toppra"),
    ],
)
def test_missing_optional_dependency_is_a_plugin_error(
    monkeypatch: pytest.MonkeyPatch, module: str, cls: str, dependency: str
) -> None:
    backend = getattr(importlib.import_module(module), cls)
    monkeypatch.setitem(sys.modules, dependency, None)  # makes ``import dependency`` fail
    with pytest.raises(PluginError) as info:
        backend()
    name = backend.name
    assert str(info.value) == (
        f"timing solver '{name}' needs {dependency}: pip install 'goc-solvers[{dependency}]'"
    )


def _cvxpy_class() -> Any:
    """The cvxpy horizon backend's class (skips when it is not registered or installed)."""
    if "cvxpy" not in registry.available("horizon"):
        pytest.skip("no 'cvxpy' horizon backend is registered")
    pytest.importorskip("cvxpy")
    return registry.load("horizon", "cvxpy")


def test_cvxpy_rejects_unknown_solver_listing_installed_ones() -> None:
    cls = _cvxpy_class()
    import cvxpy

    with pytest.raises(ConfigError, match="NOT_A_SOLVER") as raised:
        cls(solver="NOT_A_SOLVER")
    for name in cvxpy.installed_solvers():
        assert name in str(raised.value)
    assert cls(solver="clarabel").solver == "CLARABEL"
    with pytest.raises(ConfigError, match="warm_start"):
        cls(solver_options={"warm_start": False})


def test_cvxpy_missing_raises_plugin_error(monkeypatch: pytest.MonkeyPatch) -> None:
    cls = _cvxpy_class()
    monkeypatch.setitem(sys.modules, "cvxpy", None)  # makes `import cvxpy` raise ImportError
    with pytest.raises(PluginError, match=r"pip install 'goc-solvers\[cvxpy\]'"):
        cls()


def test_cvxpy_builds_once_and_reuses_the_dpp_problem() -> None:
    solver = _cvxpy_class()()
    first, second = random_instance(4), random_instance(7)
    assert solver.solve(first).info["setup"] is True
    native = solver._native
    assert native is not None and native.problem.is_dcp(dpp=True)
    assert solver.solve(second).info["setup"] is False
    assert solver._native is native
    slower = make_problem(second.q0, second.ref_pos, dt=0.1, min_distance=0.3)
    assert solver.solve(slower).info["setup"] is True  # P changed: rebuilt


def test_piqp_updates_in_place() -> None:
    from goc_solvers.horizon_piqp import PiqpHorizonSolver

    solver = PiqpHorizonSolver()
    q0 = APART[:2]
    problem = make_problem(q0, np.broadcast_to(q0, (5, 2, 4)).copy())
    assert solver.solve(problem).info["setup"] is True
    assert solver.solve(problem).info["setup"] is False

"""Every installed horizon-slot backend through the framework's horizon suite.

The suite (:mod:`goc_framework.testing.horizon`) runs every backend registered under
``goc_framework.horizon_solvers``, plus the cvxpy backend with other cvxpy solvers; here
also: every pair of installed backends agrees on random instances.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from goc_framework.planning.slots import HorizonSolution
from goc_framework.testing import Backend, horizon_suite, installed, registered
from goc_framework.testing.horizon_problems import dense_reference

# OSQP is a first-order method: ask for tight residuals and solution polishing, and still
# hold it to looser tolerances than the interior-point backends. On these QPs OSQP's Ruiz
# scaling stalls it (user_limit, or 1e-5..1e-1 m off after polishing); unscaled with
# rho = 1 it converges in ~2e4 iterations and the polished solution is exact.
OSQP_OPTIONS = {
    "eps_abs": 1e-7,
    "eps_rel": 1e-7,
    "max_iter": 100_000,
    "polishing": True,
    "scaling": 0,
    "rho": 1.0,
}


def _backends() -> list[Backend]:
    pinned = registered("horizon", "cvxpy", id="cvxpy-PIQP", optional=True, solver="PIQP")
    osqp = registered(
        "horizon", "cvxpy", id="cvxpy-OSQP", optional=True, solver="OSQP",
        solver_options=OSQP_OPTIONS,
    )  # fmt: skip
    loose = Backend(osqp.name, osqp.factory, osqp.entry, True, atol=1e-4, rtol=1e-4, feas=1e-5)
    return [*(registered("horizon", n) for n in installed("horizon")), pinned, loose]


BACKENDS = _backends()

TestHorizonBackends = horizon_suite(*BACKENDS)


def test_builtin_backends_are_registered() -> None:
    assert {"piqp", "clarabel", "cvxpy"} <= set(installed("horizon"))


@pytest.mark.parametrize("seed", [0, 7])
def test_all_backends_agree(seed: int) -> None:
    solutions: dict[str, tuple[Backend, HorizonSolution]] = {}
    problem, expected, _ = dense_reference(seed)
    for candidate in BACKENDS:
        try:
            solver = candidate.make()
        except pytest.skip.Exception:
            continue
        solutions[candidate.name] = (candidate, solver.solve(problem))
    assert len(solutions) >= 2
    for (left, a), (right, b) in itertools.combinations(solutions.values(), 2):
        assert a.success and b.success
        tol = max(left.atol, right.atol, 1e-5)
        np.testing.assert_allclose(
            a.positions, b.positions, atol=tol, err_msg=f"{left.name} vs {right.name}"
        )
        assert a.objective == pytest.approx(b.objective, rel=max(left.rtol, right.rtol))
    for candidate, solution in solutions.values():
        np.testing.assert_allclose(solution.positions, expected, atol=max(candidate.atol, 1e-5))

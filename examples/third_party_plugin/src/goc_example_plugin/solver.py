"""An augmented-Lagrangian waypoint solver on scipy's L-BFGS-B.

For ``min f(w) s.t. g(w) <= 0, lo <= w <= hi`` it minimises, over the bounds,
``L(w) = f(w) + 1/(2 rho) sum_i (max(0, lam_i + rho g_i(w))^2 - lam_i^2)`` and updates
``lam <- max(0, lam + rho g(w))``, ``rho <- 10 rho`` while the violation does not halve.
From a feasible ``w0`` (a warm start) the multipliers start at their first-order estimate
there (nonnegative least squares of ``grad f + J_A' lam = 0`` over the rows within
:data:`ACTIVE` of binding and the variables off their bounds), else at zero.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize, nnls

from goc_framework.api import WaypointProblem, WaypointSolution, WaypointSolver

FEASIBLE = 1e-4
"""Largest violation of a solution (and of a start that gets multiplier estimates)."""
ACTIVE = 1e-6
"""A row with ``g_i(w) >= -ACTIVE`` counts as binding in the multiplier estimate."""


class AugLagWaypointSolver(WaypointSolver):
    """Augmented Lagrangian outer loop, L-BFGS-B inner solves.

    Args:
        rho: Initial penalty weight.
        max_outer: Outer iterations.
        tol: Feasibility tolerance [m].
    """

    name = "auglag"

    def __init__(self, rho: float = 10.0, max_outer: int = 20, tol: float = 1e-6) -> None:
        self.rho, self.max_outer, self.tol = float(rho), int(max_outer), float(tol)

    def solve(self, problem: WaypointProblem, w0: np.ndarray) -> WaypointSolution:
        """Solve from ``w0``."""
        w = np.clip(np.asarray(w0, float), problem.lower, problem.upper)
        rho, viol, it = self.rho, problem.violation(w), 0
        lam = _multipliers(problem, w) if viol <= FEASIBLE else np.zeros(problem.m)
        bounds = list(zip(problem.lower, problem.upper, strict=True))
        for it in range(1, self.max_outer + 1):  # noqa: B007 - reported below
            res = minimize(
                _merit, w, args=(problem, lam, rho), jac=True, method="L-BFGS-B", bounds=bounds
            )
            w = res.x
            g = problem.constraints(w)
            lam = np.maximum(0.0, lam + rho * g)
            new_viol = problem.violation(w)
            if new_viol <= self.tol:
                viol = new_viol
                break
            if new_viol > 0.5 * viol:
                rho *= 10.0
            viol = new_viol
        return WaypointSolution(
            success=bool(viol <= FEASIBLE),
            w=w,
            objective=problem.objective(w),
            violation=viol,
            iterations=it,
        )


def _merit(
    w: np.ndarray, problem: WaypointProblem, lam: np.ndarray, rho: float
) -> tuple[float, np.ndarray]:
    g = problem.constraints(w)
    shifted = np.maximum(0.0, lam + rho * g)
    value = problem.objective(w) + float(shifted @ shifted - lam @ lam) / (2 * rho)
    grad = problem.gradient(w) + problem.jacobian(w).T @ shifted
    return value, grad


def _multipliers(problem: WaypointProblem, w: np.ndarray) -> np.ndarray:
    """First-order multiplier estimate at ``w`` (see the module docstring)."""
    lam = np.zeros(problem.m)
    active = np.flatnonzero(problem.constraints(w) >= -ACTIVE)
    free = (w > problem.lower + ACTIVE) & (w < problem.upper - ACTIVE)
    if active.size and free.any():
        rows = problem.jacobian(w)[np.ix_(active, np.flatnonzero(free))]
        lam[active] = nnls(rows.T, -problem.gradient(w)[free])[0]
    return lam

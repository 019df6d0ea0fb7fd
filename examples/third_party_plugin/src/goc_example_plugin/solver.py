"""An augmented-Lagrangian waypoint solver on scipy's L-BFGS-B.

For ``min f(w) s.t. g(w) <= 0, lo <= w <= hi`` it minimises, over the bounds,
``L(w) = f(w) + 1/(2 rho) sum_i (max(0, lam_i + rho g_i(w))^2 - lam_i^2)`` and updates
``lam <- max(0, lam + rho g(w))``, ``rho <- 10 rho`` while the violation does not halve.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from goc_framework.planning.problems.waypoint import WaypointProblem
from goc_framework.planning.slots import WaypointSolution, WaypointSolver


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
        lam = np.zeros(problem.m)
        rho, viol, it = self.rho, problem.violation(w), 0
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
            success=bool(viol <= 1e-4),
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

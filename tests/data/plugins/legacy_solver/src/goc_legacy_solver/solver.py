"""scipy's SLSQP as a waypoint solver, written against goc-framework 0.1.0's paths."""

from __future__ import annotations

import numpy as np
from goc_framework.slots import WaypointSolution, WaypointSolver
from scipy.optimize import minimize


class LegacySlsqp(WaypointSolver):
    """``min f(w) s.t. g(w) <= 0, lower <= w <= upper`` by SLSQP."""

    name = "legacy_slsqp"

    def __init__(self, max_iter: int = 100) -> None:
        self.max_iter = int(max_iter)

    def solve(self, problem, w0):  # problem: goc_framework.problems.waypoint.WaypointProblem
        res = minimize(
            problem.objective,
            np.clip(np.asarray(w0, float), problem.lower, problem.upper),
            jac=problem.gradient,
            method="SLSQP",
            bounds=list(zip(problem.lower, problem.upper, strict=True)),
            constraints=[
                {
                    "type": "ineq",
                    "fun": lambda w: -problem.constraints(w),
                    "jac": lambda w: -problem.jacobian(w),
                }
            ],
            options={"maxiter": self.max_iter},
        )
        viol = problem.violation(res.x)
        return WaypointSolution(
            success=bool(viol <= 1e-4),
            w=res.x,
            objective=problem.objective(res.x),
            violation=viol,
            iterations=int(res.nit),
        )

"""Waypoint slot backend: scipy's SLSQP with the problem's analytic Jacobians."""

from __future__ import annotations

import logging
import warnings

import numpy as np
from scipy.optimize import minimize

from goc_framework.interfaces.options import integer_param, real_param
from goc_framework.planning.problems.waypoint import WaypointProblem
from goc_framework.planning.slots import WaypointSolution, WaypointSolver

log = logging.getLogger(__name__)


class SlsqpWaypointSolver(WaypointSolver):
    """Sequential least squares programming (scipy), warm-started from ``w0``.

    Args:
        ftol: SLSQP's objective tolerance.
        max_iter: Iteration limit.
        feas_tol: Max violation accepted as feasible [m].
    """

    name = "slsqp"

    def __init__(self, ftol: float = 1e-7, max_iter: int = 100, feas_tol: float = 1e-4) -> None:
        self.ftol = real_param("ftol", ftol, low=0.0, strict=True)
        self.max_iter = integer_param("max_iter", max_iter)
        self.feas_tol = real_param("feas_tol", feas_tol, low=0.0, strict=True)

    def solve(self, problem: WaypointProblem, w0: np.ndarray) -> WaypointSolution:
        """Minimise ``f(w)`` s.t. ``g(w) <= 0`` and the bounds, from ``w0``."""
        if problem.n == 0:
            return WaypointSolution(True, np.zeros(0), 0.0, problem.violation(np.zeros(0)))
        w0 = np.clip(np.asarray(w0, dtype=float), problem.lower, problem.upper)
        cons = []
        if problem.m:
            cons.append(
                {
                    "type": "ineq",
                    "fun": lambda w: -problem.constraints(w),
                    "jac": lambda w: -problem.jacobian(w),
                }
            )
        bounds = list(
            zip(
                [None if np.isinf(v) else float(v) for v in problem.lower],
                [None if np.isinf(v) else float(v) for v in problem.upper],
                strict=True,
            )
        )
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = minimize(
                    problem.objective,
                    w0,
                    jac=problem.gradient,
                    method="SLSQP",
                    bounds=bounds,
                    constraints=cons,
                    options={"ftol": self.ftol, "maxiter": self.max_iter},
                )
        except (ValueError, np.linalg.LinAlgError) as exc:
            log.debug("SLSQP failed: %s", exc)
            viol = problem.violation(w0)
            return WaypointSolution(
                False, w0, problem.objective(w0), viol, info={"error": str(exc)}
            )
        w = np.asarray(res.x, dtype=float)
        viol = problem.violation(w)
        return WaypointSolution(
            success=bool(viol <= self.feas_tol),
            w=w,
            objective=float(problem.objective(w)),
            violation=viol,
            iterations=int(res.nit),
            info={"status": int(res.status), "message": str(res.message)},
        )

"""ReKep's solver for its subgoal and path problems: dual annealing, then SLSQP.

On the first iteration of a stage the problem is solved *from scratch*: a global search
(:func:`scipy.optimize.dual_annealing`, seeded, with a small budget) over a finite box on
the penalised objective ``F(x) = f(x) + mu * sum_i max(0, g_i(x))^2``, each local search
an SLSQP run on ``F`` within the box. Every solve, the first included, ends with SLSQP on
the constrained problem ``min f(x) s.t. g(x) <= 0, lower <= x <= upper``, warm-started from
the global search's point or, on later iterations, from the previous solution.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from scipy.optimize import dual_annealing, minimize

log = logging.getLogger(__name__)


class Nlp(Protocol):
    """A smooth problem ``min f(x) s.t. g(x) <= 0, lower <= x <= upper``."""

    lower: np.ndarray
    upper: np.ndarray

    def objective(self, x: np.ndarray) -> float:
        """``f(x)``."""
        ...

    def gradient(self, x: np.ndarray) -> np.ndarray:
        """``df/dx``, shape ``(n,)``."""
        ...

    def constraints(self, x: np.ndarray) -> np.ndarray:
        """``g(x)``, shape ``(m,)``."""
        ...

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """``dg/dx``, shape ``(m, n)``."""
        ...


@dataclass(frozen=True)
class SolveOptions:
    """Budgets and tolerances of a solve.

    Attributes:
        anneal_maxiter: Global-search iterations of dual annealing.
        anneal_maxfun: Soft limit on objective calls of dual annealing.
        local_maxiter: Iteration limit of each SLSQP run.
        penalty: ``mu`` of the penalised objective of the global search.
        feas_tol: Max violation accepted as feasible.
        finite_differences: Differentiate by finite differences, as ReKep does with its
            black-box constraint functions, instead of using the analytic Jacobians.
    """

    anneal_maxiter: int = 50
    anneal_maxfun: int = 3000
    local_maxiter: int = 100
    penalty: float = 1e4
    feas_tol: float = 1e-3
    finite_differences: bool = True


@dataclass
class SolveResult:
    """The outcome of a solve.

    Attributes:
        x: The solution.
        success: Whether its violation is within ``feas_tol``.
        violation: Max violation of constraints and bounds.
        objective: ``f(x)``.
        evaluations: Objective calls of the global search (0 when warm-started).
    """

    x: np.ndarray
    success: bool
    violation: float
    objective: float
    evaluations: int = 0


def violation(nlp: Nlp, x: np.ndarray) -> float:
    """Max violation of ``g(x) <= 0`` and the bounds at ``x``."""
    g = nlp.constraints(x)
    bound = max(
        float(np.max(nlp.lower - x, initial=0.0)), float(np.max(x - nlp.upper, initial=0.0))
    )
    return max(float(np.max(g, initial=0.0)), bound)


def penalised(
    nlp: Nlp, mu: float
) -> tuple[Callable[[np.ndarray], float], Callable[[np.ndarray], np.ndarray]]:
    """``F(x) = f(x) + mu |max(0, g(x))|^2`` and its gradient."""

    def fun(x: np.ndarray) -> float:
        g = np.maximum(nlp.constraints(x), 0.0)
        return float(nlp.objective(x) + mu * g @ g)

    def grad(x: np.ndarray) -> np.ndarray:
        g = np.maximum(nlp.constraints(x), 0.0)
        out = nlp.gradient(x)
        if g.size:
            out = out + 2.0 * mu * (nlp.jacobian(x).T @ g)
        return out

    return fun, grad


def anneal(
    nlp: Nlp,
    x0: np.ndarray,
    box: tuple[np.ndarray, np.ndarray],
    rng: np.random.Generator,
    opts: SolveOptions,
) -> tuple[np.ndarray, int]:
    """Dual annealing on the penalised objective over the finite ``box``.

    Returns:
        The best point found and the number of objective calls.
    """
    lo = np.asarray(box[0], float)
    hi = np.maximum(np.asarray(box[1], float), lo + 1e-6)  # dual annealing needs lo < hi
    x0 = np.clip(x0, lo, hi)
    fun, grad = penalised(nlp, opts.penalty)
    bounds = list(zip(lo, hi, strict=True))
    local: dict[str, Any] = {
        "method": "SLSQP",
        "bounds": bounds,
        "options": {"maxiter": opts.local_maxiter},
    }
    if not opts.finite_differences:
        local["jac"] = grad
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = dual_annealing(
            fun,
            bounds,
            maxiter=opts.anneal_maxiter,
            maxfun=opts.anneal_maxfun,
            minimizer_kwargs=local,
            rng=rng,
            x0=x0,
        )
    return np.asarray(res.x, float), int(res.nfev)


def refine(nlp: Nlp, x0: np.ndarray, opts: SolveOptions) -> np.ndarray:
    """SLSQP on the constrained problem from ``x0`` (``x0`` itself when SLSQP fails)."""
    x0 = np.clip(np.asarray(x0, float), nlp.lower, nlp.upper)
    analytic = not opts.finite_differences
    cons: list[dict[str, Any]] = []
    if nlp.constraints(x0).size:
        cons.append({"type": "ineq", "fun": lambda x: -nlp.constraints(x)})
        if analytic:
            cons[0]["jac"] = lambda x: -nlp.jacobian(x)
    bounds = [
        (None if np.isinf(lo) else lo, None if np.isinf(hi) else hi)
        for lo, hi in zip(nlp.lower, nlp.upper, strict=True)
    ]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = minimize(
                nlp.objective,
                x0,
                jac=nlp.gradient if analytic else None,
                method="SLSQP",
                bounds=bounds,
                constraints=cons,
                options={"maxiter": opts.local_maxiter, "ftol": 1e-9},
            )
    except (ValueError, np.linalg.LinAlgError) as exc:
        log.debug("SLSQP failed: %s", exc)
        return x0
    x = np.asarray(res.x, float)
    return x if np.all(np.isfinite(x)) else x0


def solve(
    nlp: Nlp,
    x0: np.ndarray,
    box: tuple[np.ndarray, np.ndarray],
    rng: np.random.Generator,
    opts: SolveOptions,
    from_scratch: bool,
) -> SolveResult:
    """Solve ``nlp``: dual annealing over ``box`` first when ``from_scratch``, then SLSQP.

    Args:
        nlp: The problem.
        x0: Initial point (the previous solution on later iterations).
        box: Finite ``(lower, upper)`` of the global search.
        rng: Random generator of the global search.
        opts: Budgets and tolerances.
        from_scratch: Whether to run the global search (first iteration of a stage).

    Returns:
        The solution, with its feasibility.
    """
    evaluations = 0
    x = np.asarray(x0, float)
    if x.size == 0:
        return SolveResult(x, True, violation(nlp, x), 0.0)
    if from_scratch:
        x, evaluations = anneal(nlp, x, box, rng, opts)
    x = refine(nlp, x, opts)
    viol = violation(nlp, x)
    return SolveResult(x, viol <= opts.feas_tol, viol, float(nlp.objective(x)), evaluations)

"""Helpers shared by the timing backends that search over the stacked taus (sqp, varpro)."""

from __future__ import annotations

from typing import Any

import numpy as np

from goc_framework.planning.problems.timing import TimingModel, TimingProblem, unstack_taus
from goc_framework.planning.slots import TimingSolution

__all__ = ["empty_solution", "fallback_solution", "joint_value", "warm_guess"]


def joint_value(model: TimingModel, tau: np.ndarray, vel: np.ndarray) -> float:
    """``J(tau, V)`` for stacked taus and node velocities ``(n_nodes, d)``."""
    return float(np.sum(tau) + np.sum(model.acceleration_costs(tau, vel)))


def warm_guess(problem: TimingProblem) -> np.ndarray | None:
    """The stacked ``tau_init`` when it has the right shapes and is finite, else ``None``."""
    init = problem.tau_init
    if init is None or len(init) != problem.num_agents:
        return None
    if not all(t.shape == (n_j,) for t, n_j in zip(init, problem.sizes, strict=True)):
        return None
    x = np.concatenate([*init, np.zeros(0)])
    return x if np.all(np.isfinite(x)) else None


def empty_solution(problem: TimingProblem, info: dict[str, Any]) -> TimingSolution:
    """The solution of a problem without segments (no taus, objective 0)."""
    model = problem.model
    return TimingSolution(
        success=True,
        taus=unstack_taus(problem, np.zeros(0)),
        velocities=model.split_velocities(model.velocities(np.zeros(0))),
        objective=0.0,
        info=info,
    )


def fallback_solution(
    problem: TimingProblem,
    best: dict[str, Any],
    reason: str,
    *,
    require_positive: bool = False,
) -> TimingSolution:
    """A ``success=False`` solution at the best point recorded so far.

    Args:
        problem: The timing problem.
        best: What the solve recorded: ``x`` (stacked taus), ``iterations`` and ``info``
            (each optional).
        reason: ``info["reason"]`` of the solution.
        require_positive: Also replace a recorded ``x`` with a tau ``<= 0``.

    Returns:
        The solution at ``best["x"]`` (all ``tau_min`` when it is missing, not finite or,
        with ``require_positive``, not positive) with its optimal velocities (the fixed
        ones, objective NaN, when those cannot be computed).
    """
    model = problem.model
    x = best.get("x")
    if x is None or not np.all(np.isfinite(x)) or (require_positive and not np.all(x > 0.0)):
        x = np.full(model.n, problem.tau_min)
    try:
        vel = model.velocities(x)
        objective = joint_value(model, x, vel)
    except (ArithmeticError, ValueError, np.linalg.LinAlgError):
        vel = model.fixed_values.copy()
        objective = float("nan")
    return TimingSolution(
        success=False,
        taus=unstack_taus(problem, x),
        velocities=model.split_velocities(vel),
        objective=objective,
        iterations=int(best.get("iterations", 0)),
        info={**best.get("info", {}), "reason": reason},
    )

"""Helpers shared by the timing backends that search over the stacked taus (sqp, varpro)."""

from __future__ import annotations

from typing import Any

import numpy as np

from goc_framework.planning.problems.timing import (
    TimingModel,
    TimingProblem,
    rest_to_rest_duration,
    unstack_taus,
)
from goc_framework.planning.slots import TimingSolution

__all__ = ["cold_guesses", "empty_solution", "fallback_solution", "joint_value", "warm_guess"]

COLD_GRID = 64
"""Points of the log grid on ``[tau_min, tau_max]`` searched for a first segment's basins."""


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


def cold_guesses(problem: TimingProblem, model: TimingModel) -> list[np.ndarray]:
    """One or two heuristic starts (stacked taus) for a solve without a warm start.

    Every segment starts at its rest-to-rest optimum ``(36 |dx|_w^2)^(1/4)``
    (:func:`~goc_framework.planning.problems.timing.rest_to_rest_duration`). The first
    segment of each agent instead starts at the global minimiser of the one-segment cost
    ``phi(tau) = tau + |dx - tau v0 / 2|_w^2 12 / tau^3 + |v0|_w^2 / tau`` [s] (leaving at
    ``v0``, arriving at rest) on a log grid of :data:`COLD_GRID` points. With a large ``v0``
    that cost can have two local minima (e.g. brake hard, or overshoot and come back); the
    second start puts those agents' first segments in their other basin (another local
    minimum of the grid, not adjacent to the best one).

    The starts are not clipped to ``[tau_min, tau_max]`` (the grid lies inside, a
    rest-to-rest optimum may not): every backend clips a start before using it.

    Args:
        problem: The timing problem.
        model: Its :class:`~goc_framework.planning.problems.timing.TimingModel`.

    Returns:
        ``[start]``, or ``[start, second start]`` when some first segment has two basins;
        each of shape ``(n,)`` [s].
    """
    base = rest_to_rest_duration(model.length_sq)
    first = problem.offsets[:-1][np.asarray(problem.sizes) > 0]
    grid = np.geomspace(problem.tau_min, problem.tau_max, COLD_GRID)[:, None, None]
    phi = _first_segment_costs(problem, model, first, grid)
    guess_a = base.copy()
    guess_b = base.copy()
    two_basins = False
    for col, k in enumerate(first):
        best, other = _basins(phi[:, col])
        guess_a[k] = guess_b[k] = grid[best, 0, 0]
        if other is not None:
            guess_b[k] = grid[other, 0, 0]
            two_basins = True
    return [guess_a, guess_b] if two_basins else [guess_a]


def _first_segment_costs(
    problem: TimingProblem, model: TimingModel, first: np.ndarray, grid: np.ndarray
) -> np.ndarray:
    """``phi`` of every agent's first segment (stacked index ``first``) on ``grid`` [s].

    Args:
        problem: The timing problem.
        model: Its model.
        first: Stacked indices of the first segments of the agents with segments ``(a,)``.
        grid: Durations ``(g, 1, 1)`` [s].

    Returns:
        ``(g, a)`` one-segment costs (see :func:`cold_guesses`) [s].
    """
    agents = np.flatnonzero(np.asarray(problem.sizes) > 0)
    dx = model.dx[first][None]
    v0 = np.stack([problem.v0[j] for j in agents])[None]
    m = dx - 0.5 * grid * v0
    return grid[:, :, 0] + (12.0 * m**2 / grid**3 + v0**2 / grid) @ model.weights


def _basins(vals: np.ndarray) -> tuple[int, int | None]:
    """The best local minimum of ``vals`` and the best one not adjacent to it (or ``None``).

    Args:
        vals: Values on a grid ``(g,)``; an end point counts as a local minimum when it is
            no larger than its one neighbour.

    Returns:
        ``(index of the best, index of the second basin or None)``.
    """
    is_min = np.ones(vals.size, dtype=bool)
    is_min[1:] &= vals[1:] <= vals[:-1]
    is_min[:-1] &= vals[:-1] <= vals[1:]
    minima = np.flatnonzero(is_min)
    order = minima[np.argsort(vals[minima])]
    others = order[np.abs(order - order[0]) > 1]
    return int(order[0]), (int(others[0]) if others.size else None)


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

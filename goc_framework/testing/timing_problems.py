"""Reference problems of the timing slot, their known answers and the solution check.

A backend class says what it optimises with the class attribute ``objective`` (``"paper"``
when missing):

- ``"paper"``: ``sum tau + accel_weight * acceleration cost``. Known answers: the closed
  form of a rest-to-rest segment, ``tau* = (36 w L^2)^(1/4)``; two segments tied by an eq
  row, ``t^4 = 18 w (L0^2 + L1^2)``; an active le row with gap (a scalar root); an
  independent brute-force joint solve in ``(tau, V)`` (:func:`brute_force`, scipy SLSQP
  from several starts), on small cases and on a larger one.
- ``"time_optimal"``: minimum time under ``v_max``/``a_max``. Known answers: the trapezoid /
  triangle time of a straight rest-to-rest segment (:func:`rest_to_rest_time`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pytest
from numpy.typing import ArrayLike
from scipy.optimize import minimize

from goc_framework.planning.problems.timing import TimingProblem, solution_quality
from goc_framework.planning.slots import TimingSolution, TimingSolver
from goc_framework.planning.splines import segment_acceleration_cost

OBJECTIVES = ("paper", "time_optimal")
"""What a timing backend may declare it optimises (its class attribute ``objective``)."""
FEAS = 1e-6
"""Largest violation (:func:`~goc_framework.planning.problems.timing.solution_quality`)."""


def objective_of(solver: TimingSolver | type) -> str:
    """What a backend optimises (its class attribute ``objective``, ``"paper"`` if missing)."""
    cls = solver if isinstance(solver, type) else type(solver)
    return str(getattr(cls, "objective", "paper"))


def problem_of(
    points: Sequence[ArrayLike],
    *,
    v0: Sequence[ArrayLike] | None = None,
    stops: Sequence[Sequence[bool]] | None = None,
    le: Sequence[Sequence[int]] | None = None,
    eq: Sequence[Sequence[int]] | None = None,
    limits: bool = True,
    **kwargs: Any,
) -> TimingProblem:
    """A problem from plain lists; ``limits`` adds ``v_max = 0.5``, ``a_max = 2.5`` per axis."""
    pts = [np.asarray(p, dtype=float) for p in points]
    dim = pts[0].shape[1]
    if limits:
        kwargs.setdefault("v_max", np.full(dim, 0.5))
        kwargs.setdefault("a_max", np.full(dim, 2.5))
    starts = [np.zeros(dim)] * len(pts) if v0 is None else [np.asarray(v, float) for v in v0]
    if stops is None:
        stops = [[False] * (p.shape[0] - 1) for p in pts]
    return TimingProblem(
        points=tuple(pts),
        v0=tuple(starts),
        stops=tuple(np.asarray(s, dtype=bool).reshape(-1) for s in stops),
        le=np.asarray(le if le else np.zeros((0, 4)), dtype=int).reshape(-1, 4),
        eq=np.asarray(eq if eq else np.zeros((0, 4)), dtype=int).reshape(-1, 4),
        **kwargs,
    )


def random_problem(
    seed: int,
    sizes: tuple[int, ...],
    dim: int,
    *,
    v_scale: float = 0.1,
    stops: Sequence[Sequence[bool]] | None = None,
    **kwargs: Any,
) -> TimingProblem:
    """Agents with ``sizes`` random segments in ``dim`` dimensions and random start velocities."""
    rng = np.random.default_rng(seed)
    return problem_of(
        [rng.normal(size=(n + 1, dim)) for n in sizes],
        v0=[list(v_scale * rng.normal(size=dim)) for _ in sizes],
        stops=stops,
        **kwargs,
    )


def arrival(sol: TimingSolution, j: int, lvl: int) -> float:
    """When agent ``j`` reaches its waypoint ``lvl`` (the sum of its first taus) [s]."""
    return float(np.sum(sol.taus[j][: lvl + 1]))


def check_solution(problem: TimingProblem, sol: TimingSolution, feas: float = FEAS) -> float:
    """Shapes, feasibility, fixed velocities and the reported objective; returns ``J``."""
    assert sol.success, sol.info
    assert [t.shape for t in sol.taus] == [(n,) for n in problem.sizes]
    assert [v.shape for v in sol.velocities] == [(n + 1, problem.dim) for n in problem.sizes]
    value, violation = solution_quality(problem, sol)
    assert violation <= feas, (violation, sol.info)
    for j, vel in enumerate(sol.velocities):
        np.testing.assert_allclose(vel[0], problem.v0[j], atol=feas)
        if problem.sizes[j]:
            np.testing.assert_allclose(vel[-1], 0.0, atol=feas)
            np.testing.assert_allclose(vel[1:][problem.stops[j]], 0.0, atol=feas)
    assert np.isfinite(sol.objective)
    assert sol.objective == pytest.approx(value, rel=1e-9, abs=1e-12)
    return float(value)


def rest_to_rest_time(length: float, v_max: float, a_max: float) -> float:
    """Minimum time of a straight rest-to-rest move (trapezoid or triangle profile)."""
    if length > v_max**2 / a_max:
        return length / v_max + v_max / a_max
    return float(2.0 * np.sqrt(length / a_max))


FEASIBLE: dict[str, Callable[[], TimingProblem]] = {
    "1d-rest-to-rest": lambda: problem_of([[[0.0], [1.5]]]),
    "2x3-eq-le-stop": lambda: random_problem(
        1,
        (3, 3),
        3,
        stops=[[False, True, False], [False, False, False]],
        le=[[0, 0, 1, 1]],
        eq=[[0, 2, 1, 2]],
        gap=0.3,
    ),
    "2x4-dim4-defaults": lambda: random_problem(
        2, (4, 4), 4, le=[[0, 1, 1, 2]], eq=[[0, 3, 1, 3]], gap=0.1, limits=False
    ),
    "idle+2-le": lambda: random_problem(3, (0, 2), 2, le=[[1, 0, 1, 1]], gap=0.4),
    "moving-start-weighted": lambda: random_problem(
        4, (3,), 2, v_scale=0.3, accel_weight=0.5, dim_weights=np.array([1.0, 2.0])
    ),
    "3-agents-two-eq": lambda: random_problem(
        5, (2, 3, 1), 2, eq=[[0, 1, 1, 2], [2, 0, 1, 0]], le=[[0, 0, 1, 1]]
    ),
}
"""Feasible problems every backend must solve within :data:`FEAS`."""

INFEASIBLE: dict[str, tuple[tuple[int, ...], dict[str, Any]]] = {
    "le-cycle-with-gap": ((2, 2), {"le": [[0, 0, 1, 0], [1, 0, 0, 0]], "gap": 0.5}),
    "eq-against-le": ((2, 2), {"le": [[0, 1, 1, 0]], "eq": [[0, 1, 1, 0]], "gap": 0.2}),
    "eq-against-tau-bounds": ((1, 3), {"eq": [[0, 0, 1, 2]], "tau_min": 0.5, "tau_max": 1.0}),
    "same-agent-backwards": ((3,), {"le": [[0, 2, 0, 0]]}),
}
"""Rows no timing can satisfy: ``(sizes, problem keywords)`` of :func:`random_problem`."""


def brute_force(problem: TimingProblem, starts: int = 10) -> tuple[float, np.ndarray]:
    """Best SLSQP point of the joint problem in ``(tau, V_free)`` over random starts.

    Independent of every backend: the objective is summed segment by segment from
    :func:`~goc_framework.planning.splines.segment_acceleration_cost`, the velocities are
    free variables (no elimination) and the rows are SLSQP constraints.

    Returns:
        The best feasible objective and its stacked taus.
    """
    dim, sizes = problem.dim, problem.sizes
    free = [(j, k) for j, n in enumerate(sizes) for k in range(1, n) if not problem.stops[j][k - 1]]
    n_tau = sum(sizes)
    cuts = np.cumsum(sizes)[:-1]

    def unpack(z: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        taus = list(np.split(z[:n_tau], cuts))
        vel = [np.zeros((n + 1, dim)) for n in sizes]
        for j in range(len(sizes)):
            vel[j][0] = problem.v0[j]
        for (j, k), v in zip(free, z[n_tau:].reshape(-1, dim), strict=True):
            vel[j][k] = v
        return taus, vel

    def cost(z: np.ndarray) -> float:
        taus, vel = unpack(z)
        total = float(np.sum(z[:n_tau]))
        for j, p in enumerate(problem.points):
            segments = segment_acceleration_cost(
                np.diff(p, axis=0), taus[j], vel[j][:-1], vel[j][1:], problem.dim_weights
            )
            total += problem.accel_weight * float(np.sum(segments))
        return total

    def times(z: np.ndarray, j: int, lvl: int) -> float:
        return float(np.sum(unpack(z)[0][j][: lvl + 1]))

    def after(r: np.ndarray) -> Callable[[np.ndarray], float]:
        return lambda z: times(z, r[2], r[3]) - times(z, r[0], r[1]) - problem.gap

    def together(r: np.ndarray) -> Callable[[np.ndarray], float]:
        return lambda z: times(z, r[0], r[1]) - times(z, r[2], r[3])

    cons = [{"type": "ineq", "fun": after(r)} for r in problem.le] + [
        {"type": "eq", "fun": together(r)} for r in problem.eq
    ]
    bounds = [(problem.tau_min, problem.tau_max)] * n_tau + [(None, None)] * (len(free) * dim)
    rng = np.random.default_rng(0)
    best, best_taus = np.inf, np.zeros(n_tau)
    for _ in range(starts):
        z0 = np.concatenate([rng.uniform(0.5, 4.0, n_tau), 0.3 * rng.normal(size=len(free) * dim)])
        res = minimize(
            cost, z0, method="SLSQP", bounds=bounds, constraints=cons,
            options={"ftol": 1e-13, "maxiter": 500},
        )  # fmt: skip
        taus, vel = unpack(res.x)
        sol = TimingSolution(True, taus, vel, float(res.fun))
        if res.success and solution_quality(problem, sol)[1] <= 1e-8 and res.fun < best:
            best, best_taus = float(res.fun), res.x[:n_tau].copy()
    assert np.isfinite(best), "the reference found no feasible point"
    return float(best), best_taus


BRUTE: dict[str, tuple[tuple[int, ...], dict[str, Any]]] = {
    "2x2-le-gap": ((2, 2), {"le": [[0, 1, 1, 0]], "gap": 0.3}),
    "2x3-eq-stop": (
        (3, 2),
        {"eq": [[0, 2, 1, 1]], "stops": [[False, True, False], [False, False]]},
    ),
}
"""Small cases checked against :func:`brute_force`: ``(sizes, keywords)``."""


def brute_case(case: str) -> TimingProblem:
    """The problem of :data:`BRUTE` case ``case`` (its seed is the sum of its characters)."""
    sizes, kwargs = BRUTE[case]
    return random_problem(sum(map(ord, case)), sizes, 2, v_scale=0.3, **kwargs)


def larger_problem() -> TimingProblem:
    """Two agents, four segments each in 4-D, a stop, an le row with gap and an eq row."""
    return random_problem(
        11,
        (4, 4),
        4,
        v_scale=0.3,
        stops=[[False, True, False, False], [False] * 4],
        le=[[0, 1, 1, 2]],
        eq=[[0, 3, 1, 3]],
        gap=0.1,
    )


@functools.cache
def larger_reference() -> tuple[float, np.ndarray]:
    """:func:`brute_force` on :func:`larger_problem`, once per session (it takes seconds)."""
    return brute_force(larger_problem(), starts=3)


@functools.cache
def brute_reference(case: str) -> float:
    """:func:`brute_force`'s objective on :data:`BRUTE` case ``case``, once per session."""
    return brute_force(brute_case(case))[0]

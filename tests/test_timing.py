"""Tests of the timing problem (exact velocity elimination) and the timing backends."""

from __future__ import annotations

import dataclasses
from importlib.metadata import entry_points

import numpy as np
import pytest
from scipy.optimize import minimize, minimize_scalar

from goc_framework.errors import GocError
from goc_framework.planning.problems.timing import (
    TimingProblem,
    TimingProblemError,
    arrival_matrix,
    constraint_matrices,
    constraint_violation,
    objective_and_gradient,
    objective_gradient_hessian,
    optimal_velocities,
    stack_taus,
    total_objective,
    unstack_taus,
)
from goc_framework.planning.slots import TimingSolver
from goc_framework.planning.splines import HermiteSpline, segment_acceleration_cost

# backends that minimise the paper's objective (time-optimal ones have their own oracles in
# tests/conformance/test_timing_backends.py)
TIMING_BACKENDS = sorted(
    (
        ep
        for ep in entry_points(group="goc_framework.timing_solvers")
        if getattr(ep.load(), "objective", "paper") == "paper"
    ),
    key=lambda ep: ep.name,
)


@pytest.fixture(params=TIMING_BACKENDS, ids=lambda ep: ep.name)
def solver(request: pytest.FixtureRequest) -> TimingSolver:
    backend = request.param.load()()
    assert isinstance(backend, TimingSolver)
    return backend


def make_problem(
    seed: int,
    sizes: tuple[int, ...],
    dim: int = 3,
    *,
    le: list[list[int]] | None = None,
    eq: list[list[int]] | None = None,
    stops: tuple[list[bool], ...] | None = None,
    gap: float = 0.0,
    v_scale: float = 0.3,
    scale: float = 1.0,
    **kwargs: object,
) -> TimingProblem:
    rng = np.random.default_rng(seed)
    points = tuple(scale * rng.normal(size=(n + 1, dim)) for n in sizes)
    v0 = tuple(v_scale * rng.normal(size=dim) for _ in sizes)
    if stops is None:
        stop_arrays = tuple(np.zeros(n, dtype=bool) for n in sizes)
    else:
        stop_arrays = tuple(np.array(s, dtype=bool) for s in stops)
    return TimingProblem(
        points=points,
        v0=v0,
        stops=stop_arrays,
        le=np.array(le if le else np.zeros((0, 4)), dtype=int).reshape(-1, 4),
        eq=np.array(eq if eq else np.zeros((0, 4)), dtype=int).reshape(-1, 4),
        gap=gap,
        **kwargs,  # type: ignore[arg-type]
    )


# -- an independent reference implementation of the joint problem ------------------------


def free_nodes(problem: TimingProblem) -> list[tuple[int, int]]:
    """(agent, knot) of every free velocity."""
    out = []
    for j, n_j in enumerate(problem.sizes):
        for node in range(1, n_j):
            if not problem.stops[j][node - 1]:
                out.append((j, node))
    return out


def assemble_velocities(problem: TimingProblem, v_free: np.ndarray) -> list[np.ndarray]:
    vel = [np.zeros((n_j + 1, problem.dim)) for n_j in problem.sizes]
    for j in range(problem.num_agents):
        vel[j][0] = problem.v0[j]
    for (j, node), v in zip(free_nodes(problem), v_free.reshape(-1, problem.dim), strict=True):
        vel[j][node] = v
    return vel


def joint_cost(problem: TimingProblem, taus: list[np.ndarray], vel: list[np.ndarray]) -> float:
    total = 0.0
    for j, p in enumerate(problem.points):
        for i in range(p.shape[0] - 1):
            total += taus[j][i] + problem.accel_weight * float(
                segment_acceleration_cost(
                    p[i + 1] - p[i], taus[j][i], vel[j][i], vel[j][i + 1], problem.dim_weights
                )
            )
    return total


def arrival(taus: list[np.ndarray], j: int, lvl: int) -> float:
    return float(np.sum(taus[j][: lvl + 1]))


def check_feasible(problem: TimingProblem, taus: list[np.ndarray], atol: float = 1e-7) -> None:
    for j, t in enumerate(taus):
        assert t.shape == (problem.sizes[j],)
        assert np.all(t >= problem.tau_min - atol)
        assert np.all(t <= problem.tau_max + atol)
    for ja, la, jb, lb in problem.le:
        assert arrival(taus, ja, la) + problem.gap <= arrival(taus, jb, lb) + atol
    for ja, la, jb, lb in problem.eq:
        assert arrival(taus, ja, la) == pytest.approx(arrival(taus, jb, lb), abs=atol)


def brute_force(problem: TimingProblem, starts: int = 24, seed: int = 0) -> float:
    """Best objective of SLSQP on the joint problem in (tau, V) from many random starts."""
    sizes = problem.sizes
    n = sum(sizes)
    n_free = len(free_nodes(problem)) * problem.dim
    cuts = np.cumsum(sizes)[:-1]

    def split(z: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        return list(np.split(z[:n], cuts)), assemble_velocities(problem, z[n:])

    def fun(z: np.ndarray) -> float:
        taus, vel = split(z)
        return joint_cost(problem, taus, vel)

    cons = []
    for ja, la, jb, lb in problem.le:
        cons.append(
            {
                "type": "ineq",
                "fun": lambda z, r=(ja, la, jb, lb): (
                    arrival(split(z)[0], r[2], r[3])
                    - arrival(split(z)[0], r[0], r[1])
                    - problem.gap
                ),
            }
        )
    for ja, la, jb, lb in problem.eq:
        cons.append(
            {
                "type": "eq",
                "fun": lambda z, r=(ja, la, jb, lb): (
                    arrival(split(z)[0], r[0], r[1]) - arrival(split(z)[0], r[2], r[3])
                ),
            }
        )
    bounds = [(problem.tau_min, problem.tau_max)] * n + [(None, None)] * n_free
    rng = np.random.default_rng(seed)
    best = np.inf
    for _ in range(starts):
        z0 = np.concatenate(
            [np.exp(rng.uniform(np.log(0.2), np.log(5.0), size=n)), rng.normal(size=n_free)]
        )
        res = minimize(
            fun,
            z0,
            method="SLSQP",
            bounds=bounds,
            constraints=cons,
            options={"ftol": 1e-14, "maxiter": 1000},
        )
        taus, _ = split(res.x)
        try:
            check_feasible(problem, taus, atol=1e-8)
        except AssertionError:
            continue
        best = min(best, float(res.fun))
    assert np.isfinite(best), "the reference found no feasible point"
    return best


# -- the problem definition --------------------------------------------------------------


def test_problem_validation() -> None:
    with pytest.raises(TimingProblemError):
        make_problem(0, (2, 1), le=[[0, 2, 1, 0]])
    with pytest.raises(TimingProblemError):
        make_problem(0, (2, 0), eq=[[0, 1, 1, 0]])
    with pytest.raises(TimingProblemError):
        make_problem(0, (2,), stops=([True],))
    with pytest.raises(TimingProblemError) as info:
        make_problem(0, (2,), tau_min=0.0)
    assert isinstance(info.value, GocError)


def test_problem_is_read_only_and_keyed() -> None:
    a = make_problem(1, (2, 3), le=[[0, 0, 1, 1]], eq=[[0, 1, 1, 2]], stops=([1, 0], [0, 0, 1]))
    b = make_problem(2, (2, 3), le=[[0, 0, 1, 1]], eq=[[0, 1, 1, 2]], stops=([1, 0], [0, 0, 1]))
    c = make_problem(2, (2, 3), le=[[0, 0, 1, 1]], eq=[[0, 1, 1, 2]])
    assert hash(a.structure_key) == hash(b.structure_key)
    assert a.structure_key == b.structure_key
    assert a.structure_key != c.structure_key
    with pytest.raises(ValueError, match="read-only"):
        a.points[0][0, 0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.gap = 1.0  # type: ignore[misc]


def test_stack_unstack_roundtrip() -> None:
    problem = make_problem(3, (2, 0, 3))
    taus = [np.array([1.0, 2.0]), np.zeros(0), np.array([3.0, 4.0, 5.0])]
    x = stack_taus(problem, taus)
    np.testing.assert_array_equal(x, [1, 2, 3, 4, 5])
    back = unstack_taus(problem, x)
    for got, want in zip(back, taus, strict=True):
        np.testing.assert_array_equal(got, want)
    with pytest.raises(TimingProblemError):
        stack_taus(problem, [np.ones(2), np.ones(1), np.ones(3)])
    with pytest.raises(TimingProblemError):
        stack_taus(problem, np.ones(4))


def test_constraint_matrices_match_arrival_times() -> None:
    problem = make_problem(4, (3, 2), le=[[0, 1, 1, 0], [1, 1, 0, 2]], eq=[[0, 2, 1, 1]], gap=0.25)
    rng = np.random.default_rng(0)
    x = rng.uniform(0.5, 2.0, size=5)
    taus = unstack_taus(problem, x)
    a_le, b_le, a_eq, b_eq = constraint_matrices(problem)
    want_le = [arrival(taus, ja, la) - arrival(taus, jb, lb) for ja, la, jb, lb in problem.le]
    want_eq = [arrival(taus, ja, la) - arrival(taus, jb, lb) for ja, la, jb, lb in problem.eq]
    np.testing.assert_allclose(a_le @ x, want_le)
    np.testing.assert_allclose(b_le, -0.25)
    np.testing.assert_allclose(a_eq @ x, want_eq)
    np.testing.assert_allclose(b_eq, 0.0)
    arr = arrival_matrix(problem) @ x
    np.testing.assert_allclose(
        arr,
        [
            arrival(taus, 0, 0),
            arrival(taus, 0, 1),
            arrival(taus, 0, 2),
            arrival(taus, 1, 0),
            arrival(taus, 1, 1),
        ],
    )
    # the violation is the largest bound, le or |eq| residual (0 when all hold), each from
    # the arrival times; without the le rows every other term is the largest in some case
    no_rows = np.zeros((0, 4), dtype=int)
    only_eq = dataclasses.replace(problem, le=no_rows)
    cases = [
        (problem, x),
        (dataclasses.replace(problem, le=no_rows, eq=no_rows), np.ones(5)),  # all hold: 0
        *((problem, y) for y in rng.uniform(-1.0, 4.0, size=(20, 5))),
        *((only_eq, y) for y in rng.uniform(-1.0, 4.0, size=(20, 5))),
        (only_eq, np.array([-1.0, 1.0, 1.0, 1.0, 0.0])),  # a tau below tau_min
        (only_eq, np.array([1.0, 1.0, 31.0, 31.0, 2.0])),  # a tau above tau_max
        (only_eq, np.array([1.0, 1.0, 3.0, 1.0, 1.0])),  # agent 0 arrives later
        (only_eq, np.array([1.0, 1.0, 1.0, 2.0, 2.0])),  # agent 1 arrives later
    ]
    largest: set[str] = set()
    for prob, y in cases:
        terms = residuals(prob, y)
        assert constraint_violation(prob, y) == pytest.approx(max(0.0, *terms.values()))
        largest.add(max(terms, key=terms.__getitem__))
    assert largest == {"below", "above", "le", "eq+", "eq-"}


def residuals(problem: TimingProblem, x: np.ndarray) -> dict[str, float]:
    """The largest residual of each kind of timing constraint at the stacked taus ``x``.

    Args:
        problem: The timing problem.
        x: Stacked taus [s].

    Returns:
        ``below``: ``tau_min - tau``; ``above``: ``tau - tau_max``; ``le``: the arrival at
        a row's first waypoint plus the gap minus the arrival at its second; ``eq+`` and
        ``eq-``: the difference of an eq row's arrivals and its negative (``-inf`` without
        rows of the kind) [s].
    """
    t = unstack_taus(problem, x)
    le = [arrival(t, a, la) + problem.gap - arrival(t, b, lb) for a, la, b, lb in problem.le]
    eq = [arrival(t, a, la) - arrival(t, b, lb) for a, la, b, lb in problem.eq]
    return {
        "below": float(np.max(problem.tau_min - x)),
        "above": float(np.max(x - problem.tau_max)),
        "le": max(le, default=-np.inf),
        "eq+": max(eq, default=-np.inf),
        "eq-": max((-e for e in eq), default=-np.inf),
    }


@pytest.mark.parametrize("seed", range(4))
def test_optimal_velocities_match_scipy(seed: int) -> None:
    problem = make_problem(
        seed,
        (4, 3, 1, 0),
        dim=3,
        stops=([False, True, False, False], [False, False, False], [False], []),
        accel_weight=0.8,
        dim_weights=np.array([1.0, 2.5, 0.3]),
    )
    rng = np.random.default_rng(seed + 10)
    x = rng.uniform(0.3, 2.5, size=problem.num_taus)
    taus = unstack_taus(problem, x)
    vel, cost = optimal_velocities(problem, x)

    def fun(v_free: np.ndarray) -> float:
        return joint_cost(problem, taus, assemble_velocities(problem, v_free))

    n_free = len(free_nodes(problem)) * problem.dim
    res = minimize(fun, np.zeros(n_free), method="BFGS", options={"gtol": 1e-11})
    ref = assemble_velocities(problem, res.x)
    for got, want in zip(vel, ref, strict=True):
        np.testing.assert_allclose(got, want, atol=1e-5)
    assert problem.accel_weight * cost + float(np.sum(x)) == pytest.approx(res.fun, rel=1e-10)
    assert total_objective(problem, taus, vel) == pytest.approx(res.fun, rel=1e-10)
    # Fixed velocities: start, stops and ends; the idle agent keeps only its v0 row.
    for j, v in enumerate(vel):
        assert v.shape == (problem.sizes[j] + 1, problem.dim)
        np.testing.assert_array_equal(v[0], problem.v0[j])
        if problem.sizes[j]:
            np.testing.assert_array_equal(v[-1], 0.0)
    np.testing.assert_array_equal(vel[0][2], 0.0)


def test_optimal_velocities_make_free_knots_c2() -> None:
    """Free knot velocities minimise int |x''|^2, so the acceleration is continuous there."""
    problem = make_problem(5, (5,), dim=2, stops=([False, False, True, False, False],))
    x = np.array([0.8, 1.2, 0.7, 1.5, 1.1])
    vel, _ = optimal_velocities(problem, x)
    spline = HermiteSpline(problem.points[0], vel[0], x)
    knots = spline.knot_times
    for node in (1, 2, 4):
        before = spline.acceleration(knots[node] - 1e-9)
        after = spline.acceleration(knots[node] + 1e-9)
        np.testing.assert_allclose(before, after, atol=1e-5)
    # At the stop knot the acceleration generally jumps.
    jump = spline.acceleration(knots[3] + 1e-9) - spline.acceleration(knots[3] - 1e-9)
    assert np.max(np.abs(jump)) > 1e-3


@pytest.mark.parametrize("seed", range(4))
def test_envelope_gradient_and_hessian_match_finite_differences(seed: int) -> None:
    problem = make_problem(
        seed,
        (3, 2, 0),
        dim=4,
        v_scale=1.0,
        stops=([False, True, False], [False, False], []),
        accel_weight=1.3,
        dim_weights=np.array([1.0, 0.5, 2.0, 0.1]),
    )
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.5, 2.0, size=problem.num_taus)
    f, grad = objective_and_gradient(problem, x)
    f2, grad2, hess = objective_gradient_hessian(problem, x)
    assert f == pytest.approx(f2, rel=1e-14)
    np.testing.assert_allclose(grad, grad2, rtol=1e-13)
    h = 1e-6
    fd_grad = np.zeros_like(x)
    fd_hess = np.zeros((x.size, x.size))
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        fd_grad[i] = (
            objective_and_gradient(problem, x + e)[0] - objective_and_gradient(problem, x - e)[0]
        ) / (2 * h)
        fd_hess[:, i] = (
            objective_and_gradient(problem, x + e)[1] - objective_and_gradient(problem, x - e)[1]
        ) / (2 * h)
    scale = max(1.0, float(np.max(np.abs(grad))))
    np.testing.assert_allclose(grad, fd_grad, atol=1e-6 * scale)
    np.testing.assert_allclose(hess, fd_hess, atol=1e-5 * max(1.0, float(np.max(np.abs(hess)))))
    np.testing.assert_allclose(hess, hess.T)


def test_objective_rejects_bad_taus() -> None:
    problem = make_problem(0, (2,))
    with pytest.raises(TimingProblemError):
        objective_and_gradient(problem, np.array([1.0, 0.0]))
    with pytest.raises(TimingProblemError):
        optimal_velocities(problem, np.array([1.0]))


# -- the backends ------------------------------------------------------------------------

CASES = {
    "1x1": {"sizes": (1,)},
    "1x1-moving": {"sizes": (1,), "v_scale": 0.8},
    "1x3-stop": {"sizes": (3,), "stops": ([False, True, False],)},
    "1x3-weighted": {
        "sizes": (3,),
        "accel_weight": 0.3,
        "dim_weights": np.array([2.0, 1.0, 0.5]),
    },
    "2x2-le-gap": {"sizes": (2, 2), "le": [[0, 0, 1, 1]], "gap": 0.5},
    "2x2-le-active": {"sizes": (2, 2), "le": [[0, 1, 1, 0]], "gap": 0.3},
    "3+2-eq": {"sizes": (3, 2), "eq": [[0, 2, 1, 1]]},
    "3+2-eq-le-stop": {
        "sizes": (3, 2),
        "eq": [[0, 1, 1, 0]],
        "le": [[1, 1, 0, 2]],
        "gap": 0.2,
        "stops": ([True, False, False], [False, False]),
    },
    "1+3-eq-last": {"sizes": (1, 3), "eq": [[0, 0, 1, 2]]},
    "2x3-two-eq": {"sizes": (3, 3), "eq": [[0, 0, 1, 1], [0, 2, 1, 2]]},
    "idle+2-le": {"sizes": (0, 2), "le": [[1, 0, 1, 1]], "gap": 0.4},
    "le-implied-by-eq": {"sizes": (2, 2), "eq": [[0, 1, 1, 1]], "le": [[0, 1, 1, 1]]},
    "same-agent-le": {"sizes": (3,), "le": [[0, 0, 0, 2]], "gap": 4.0},
    "zero-dim-weight": {
        "sizes": (2, 1),
        "eq": [[0, 1, 1, 0]],
        "dim_weights": np.array([1.0, 0.0, 0.0]),
    },
    # Large initial velocities: the one-segment cost has two basins.
    "fast-1x1": {"sizes": (1,), "v_scale": 3.0},
    "fast-1x2-stop": {"sizes": (2,), "v_scale": 5.0, "stops": ([False, True],)},
    "fast-2x2-eq": {"sizes": (2, 2), "v_scale": 3.0, "eq": [[0, 1, 1, 1]]},
}


def tau_bound_case(which: str) -> TimingProblem:
    """Hand-made problems whose tau bounds are active at the optimum."""
    if which == "tau-min-active":
        # A tiny hop: its rest-to-rest optimum (36 * 1e-6)^(1/4) = 0.08 s < tau_min.
        return TimingProblem(
            points=(np.array([[0.0, 0.0], [1e-3, 0.0], [2.0, 0.0]]),),
            v0=(np.zeros(2),),
            stops=(np.array([True, False]),),
            le=np.zeros((0, 4), dtype=int),
            eq=np.zeros((0, 4), dtype=int),
            tau_min=0.3,
        )
    # Agent 1 would like about (36 * 9)^(1/4) = 4.2 s for its single segment.
    return TimingProblem(
        points=(
            np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]]),
            np.array([[0.0, 1.0], [3.0, 1.0]]),
        ),
        v0=(np.zeros(2), np.zeros(2)),
        stops=(np.zeros(2, dtype=bool), np.zeros(1, dtype=bool)),
        le=np.zeros((0, 4), dtype=int),
        eq=np.array([[0, 1, 1, 0]]),
        tau_max=3.0,
    )


@pytest.mark.parametrize("which", ["tau-min-active", "tau-max-active"])
def test_active_tau_bounds_match_brute_force(solver: TimingSolver, which: str) -> None:
    problem = tau_bound_case(which)
    sol = solver.solve(problem)
    assert sol.success, sol.info
    check_feasible(problem, sol.taus)
    x = stack_taus(problem, sol.taus)
    bound = problem.tau_min if which == "tau-min-active" else problem.tau_max
    assert np.min(np.abs(x - bound)) < 1e-9
    assert sol.objective == pytest.approx(brute_force(problem), rel=1e-6)


@pytest.mark.parametrize("case", sorted(CASES))
def test_matches_brute_force(solver: TimingSolver, case: str) -> None:
    spec = dict(CASES[case])
    seed = sum(map(ord, case))
    problem = make_problem(seed, **spec)  # type: ignore[arg-type]
    sol = solver.solve(problem)
    assert sol.success, sol.info
    check_feasible(problem, sol.taus)
    for j, v in enumerate(sol.velocities):
        assert v.shape == (problem.sizes[j] + 1, problem.dim)
        np.testing.assert_allclose(v[0], problem.v0[j])
    assert sol.objective == pytest.approx(total_objective(problem, sol.taus, sol.velocities))
    ref = brute_force(problem)
    assert sol.objective == pytest.approx(ref, rel=1e-6)


def test_constraints_that_should_be_active_are(solver: TimingSolver) -> None:
    # Agent 1's first waypoint is close, agent 0's second is far: the le row binds.
    problem = TimingProblem(
        points=(
            np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]]),
            np.array([[0.0, 1.0], [0.1, 1.0], [0.2, 1.0]]),
        ),
        v0=(np.zeros(2), np.zeros(2)),
        stops=(np.zeros(2, bool), np.zeros(2, bool)),
        le=np.array([[0, 1, 1, 0]]),
        eq=np.zeros((0, 4), dtype=int),
        gap=0.5,
    )
    sol = solver.solve(problem)
    assert sol.success
    t_a = float(np.sum(sol.taus[0]))
    t_b = float(sol.taus[1][0])
    assert t_a + 0.5 == pytest.approx(t_b, abs=1e-7)


@pytest.mark.parametrize("case", ["3+2-eq-le-stop", "2x2-le-active", "2x3-two-eq"])
def test_warm_start_from_solution(solver: TimingSolver, case: str) -> None:
    spec = dict(CASES[case])
    problem = make_problem(sum(map(ord, case)), **spec)  # type: ignore[arg-type]
    cold = solver.solve(problem)
    assert cold.success
    warm = solver.solve(dataclasses.replace(problem, tau_init=tuple(cold.taus)))
    assert warm.success
    assert warm.objective == pytest.approx(cold.objective, rel=1e-10)
    for a, b in zip(warm.taus, cold.taus, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-6)
    assert warm.iterations <= cold.iterations


def test_warm_start_on_perturbed_problem(solver: TimingSolver) -> None:
    problem = make_problem(11, (4, 4), dim=4, le=[[0, 1, 1, 2]], eq=[[0, 3, 1, 3]], gap=0.1)
    first = solver.solve(problem)
    assert first.success
    rng = np.random.default_rng(5)
    moved = dataclasses.replace(
        problem,
        points=tuple(p + 0.02 * rng.normal(size=p.shape) for p in problem.points),
        tau_init=tuple(first.taus),
    )
    warm = solver.solve(moved)
    cold = solver.solve(dataclasses.replace(moved, tau_init=None))
    assert warm.success
    assert cold.success
    assert warm.objective == pytest.approx(cold.objective, rel=1e-8)
    check_feasible(moved, warm.taus)


def test_bad_warm_start_is_ignored(solver: TimingSolver) -> None:
    problem = make_problem(12, (2, 2), eq=[[0, 1, 1, 1]])
    ref = solver.solve(problem)
    for init in ((np.ones(3), np.ones(2)), (np.ones(2),), (np.full(2, np.nan), np.ones(2))):
        sol = solver.solve(dataclasses.replace(problem, tau_init=init))
        assert sol.success
        assert sol.objective == pytest.approx(ref.objective, rel=1e-8)
    # An infeasible but well-shaped warm start is repaired.
    sol = solver.solve(dataclasses.replace(problem, tau_init=(np.array([0.1, 5.0]), np.ones(2))))
    assert sol.success
    assert sol.objective == pytest.approx(ref.objective, rel=1e-8)


@pytest.mark.parametrize(
    ("sizes", "kwargs"),
    [
        ((2, 2), {"le": [[0, 0, 1, 0]], "eq": [[0, 0, 1, 0]], "gap": 0.5}),
        ((3,), {"eq": [[0, 0, 0, 2]]}),
        ((1, 3), {"eq": [[0, 0, 1, 2]], "tau_min": 0.5, "tau_max": 1.0}),
        ((2, 2), {"le": [[0, 1, 1, 0], [1, 1, 0, 0]]}),
        ((3, 2), {"eq": [[0, 2, 1, 1]], "tau_min": 0.9, "tau_max": 1.1}),
    ],
)
def test_infeasible_returns_failure(
    solver: TimingSolver, sizes: tuple[int, ...], kwargs: dict[str, object]
) -> None:
    problem = make_problem(13, sizes, **kwargs)  # type: ignore[arg-type]
    sol = solver.solve(problem)
    assert not sol.success
    assert [t.shape for t in sol.taus] == [(n,) for n in sizes]
    assert [v.shape for v in sol.velocities] == [(n + 1, problem.dim) for n in sizes]


def test_nan_input_returns_failure(solver: TimingSolver) -> None:
    problem = make_problem(14, (2, 1))
    points = (problem.points[0].copy(), problem.points[1].copy())
    points[0][1, 0] = np.nan
    sol = solver.solve(dataclasses.replace(problem, points=points))
    assert not sol.success


def test_all_idle(solver: TimingSolver) -> None:
    problem = make_problem(15, (0, 0), dim=4)
    sol = solver.solve(problem)
    assert sol.success
    assert [t.shape for t in sol.taus] == [(0,), (0,)]
    for j, v in enumerate(sol.velocities):
        assert v.shape == (1, 4)
        np.testing.assert_allclose(v[0], problem.v0[j])
    assert sol.objective == 0.0


def test_redundant_eq_rows(solver: TimingSolver) -> None:
    base = make_problem(21, (1, 2, 1), eq=[[0, 0, 1, 1], [1, 1, 2, 0]])
    redundant = dataclasses.replace(
        base, eq=np.array([[0, 0, 1, 1], [1, 1, 2, 0], [0, 0, 2, 0], [1, 1, 0, 0], [0, 0, 0, 0]])
    )
    a, b = solver.solve(base), solver.solve(redundant)
    assert a.success
    assert b.success
    assert b.objective == pytest.approx(a.objective, rel=1e-9)
    check_feasible(redundant, b.taus)


def test_fixed_taus(solver: TimingSolver) -> None:
    problem = make_problem(22, (2, 2), eq=[[0, 1, 1, 1]], tau_min=1.0, tau_max=1.0)
    sol = solver.solve(problem)
    assert sol.success
    for t in sol.taus:
        np.testing.assert_allclose(t, 1.0, atol=1e-12)
    vel, _ = optimal_velocities(problem, sol.taus)
    for got, want in zip(sol.velocities, vel, strict=True):
        np.testing.assert_allclose(got, want, atol=1e-12)


@pytest.mark.parametrize("speed", [-4.0, 2.0, 3.0, 5.0, 6.0])
def test_single_segment_global_optimum(solver: TimingSolver, speed: float) -> None:
    """A fast start towards (or away from) a close target: f(tau) can have two basins."""
    problem = TimingProblem(
        points=(np.array([[0.0, 0.0], [1.0, 0.5]]),),
        v0=(np.array([speed, 0.0]),),
        stops=(np.zeros(1, dtype=bool),),
        le=np.zeros((0, 4), dtype=int),
        eq=np.zeros((0, 4), dtype=int),
    )
    dx = problem.points[0][1] - problem.points[0][0]

    def phi(tau: float) -> float:
        return tau + float(segment_acceleration_cost(dx, tau, problem.v0[0], np.zeros(2)))

    grid = np.geomspace(problem.tau_min, problem.tau_max, 20001)
    values = np.array([phi(t) for t in grid])
    k = int(np.argmin(values))
    ref = minimize_scalar(
        phi,
        bounds=(grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]),
        method="bounded",
        options={"xatol": 1e-12},
    )
    sol = solver.solve(problem)
    assert sol.success
    assert sol.objective == pytest.approx(ref.fun, rel=1e-9)
    assert sol.taus[0][0] == pytest.approx(ref.x, rel=1e-5)

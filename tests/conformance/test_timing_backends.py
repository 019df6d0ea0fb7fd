"""Conformance suite of the timing slot: every installed backend on problems with known answers.

Every backend registered under ``goc_framework.timing_solvers`` is run (one whose optional
dependency is missing is skipped with its ``pip install`` hint), plus the SQP backend with
PIQP as its QP solver. A backend class says what it optimises with the class attribute
``objective`` (``"paper"`` when missing):

- ``"paper"``: ``sum tau + accel_weight * acceleration cost``. Known answers: the closed
  form of a rest-to-rest segment, ``tau* = (36 w L^2)^(1/4)``; two segments tied by an eq
  row, ``t^4 = 18 w (L0^2 + L1^2)``; an active le row with gap (a scalar root); an
  independent brute-force joint solve in ``(tau, V)`` (scipy SLSQP from several starts),
  on small cases and on a larger one (two agents, four segments each in 4-D, stop, rows).
- ``"time_optimal"``: minimum time under ``v_max``/``a_max``. Known answers: the trapezoid /
  triangle time of a straight rest-to-rest segment, synchronisation by eq/le rows
  (``max`` of the agents' times, or the time plus the gap), velocity limits at the knots.

Every backend: on every feasible case :func:`solution_quality` reports a violation
``<= 1e-6`` (tau bounds, le/eq rows, ``V(0) = v0``, rest at stops and ends); infeasible rows
give ``success=False`` without an exception.
"""

from __future__ import annotations

import functools
import importlib
import sys
from dataclasses import dataclass, replace
from importlib.metadata import EntryPoint, entry_points

import numpy as np
import pytest
from scipy.optimize import brentq, minimize

from goc_framework.errors import ConfigError, PluginError
from goc_framework.planning.problems.timing import (
    TimingProblem,
    TimingProblemError,
    constraint_violation,
    optimal_velocities,
    solution_quality,
    stack_taus,
    total_objective,
)
from goc_framework.planning.slots import TimingSolution, TimingSolver
from goc_framework.planning.splines import segment_acceleration_cost

GROUP = "goc_framework.timing_solvers"
OBJECTIVES = ("paper", "time_optimal")
FEAS = 1e-6

# ----------------------------------------------------------------------------- backends


def _registered() -> dict[str, EntryPoint]:
    return {ep.name: ep for ep in entry_points(group=GROUP)}


def _load(ep: EntryPoint, **params: object) -> TimingSolver:
    """Instantiate an entry point's backend; skip (with its message) when it needs an install."""
    try:
        return ep.load()(**params)
    except PluginError as error:
        if "pip install" in str(error):
            pytest.skip(str(error))
        raise


@dataclass(frozen=True)
class Backend:
    """A timing solver factory.

    Attributes:
        name: Test id.
        entry: Entry point name.
        params: Constructor keyword arguments.
    """

    name: str
    entry: str
    params: tuple[tuple[str, object], ...] = ()

    def make(self) -> TimingSolver:
        """A fresh solver (skips when the backend or its QP solver is unavailable)."""
        ep = _registered().get(self.entry)
        if ep is None:
            pytest.skip(f"no {self.entry!r} timing backend is registered")
        try:
            solver = _load(ep, **dict(self.params))
        except ConfigError as error:
            pytest.skip(f"{self.name}: {error}")
        assert isinstance(solver, TimingSolver)
        return solver


BACKENDS = [Backend(name, name) for name in sorted(_registered())]
if "sqp" in _registered():
    BACKENDS.append(Backend("sqp-PIQP", "sqp", (("solver", "PIQP"),)))


def objective_of(solver: TimingSolver | type) -> str:
    """What a backend optimises (its class attribute ``objective``, ``"paper"`` if missing)."""
    cls = solver if isinstance(solver, type) else type(solver)
    return str(getattr(cls, "objective", "paper"))


def _declared(backend: Backend) -> str | None:
    """The objective the backend's class declares, ``None`` when its module fails to import."""
    try:
        return objective_of(_registered()[backend.entry].load())
    except Exception:  # reported by the fixture, which instantiates it
        return None


def _params(objective: str | None) -> list[object]:
    """Backends declaring ``objective`` (all when ``None``; unloadable ones always)."""
    return [
        pytest.param(b, id=b.name)
        for b in BACKENDS
        if objective is None or _declared(b) in (objective, None)
    ]


_CACHE: dict[str, TimingSolver] = {}


def _instance(backend: Backend) -> TimingSolver:
    """One solver per backend for the whole session (backends may cache structures)."""
    if backend.name not in _CACHE:
        _CACHE[backend.name] = backend.make()
    return _CACHE[backend.name]


@pytest.fixture(params=_params(None))
def solver(request: pytest.FixtureRequest) -> TimingSolver:
    """Every backend."""
    return _instance(request.param)


@pytest.fixture(params=_params("paper"))
def paper(request: pytest.FixtureRequest) -> TimingSolver:
    """Backends that minimise ``sum tau + accel_weight * acceleration cost``."""
    return _instance(request.param)


@pytest.fixture(params=_params("time_optimal"))
def time_optimal(request: pytest.FixtureRequest) -> TimingSolver:
    """Backends that minimise time under velocity and acceleration limits."""
    return _instance(request.param)


def test_every_registered_backend_is_in_the_suite() -> None:
    assert {"varpro", "sqp", "toppra"} <= set(_registered())
    assert set(_registered()) <= {b.entry for b in BACKENDS}


def test_backend_declares_a_known_objective(solver: TimingSolver) -> None:
    assert objective_of(solver) in OBJECTIVES
    assert solver.name in _registered()


@pytest.mark.parametrize(
    ("module", "cls", "dependency"),
    [
        ("goc_solvers.timing_sqp", "SqpTimingSolver", "cvxpy"),
        ("goc_solvers.timing_toppra", "ToppraTimingSolver", "toppra"),
    ],
)
def test_missing_optional_dependency_is_a_plugin_error(
    monkeypatch: pytest.MonkeyPatch, module: str, cls: str, dependency: str
) -> None:
    backend = getattr(importlib.import_module(module), cls)
    monkeypatch.setitem(sys.modules, dependency, None)  # makes ``import dependency`` fail
    with pytest.raises(PluginError) as info:
        backend()
    name = backend.name
    assert str(info.value) == (
        f"timing solver '{name}' needs {dependency}: pip install 'goc-solvers[{dependency}]'"
    )


# ----------------------------------------------------------------------------- helpers


def problem_of(
    points: list[list[list[float]]] | list[np.ndarray],
    *,
    v0: list[list[float]] | None = None,
    stops: list[list[bool]] | None = None,
    le: list[list[int]] | None = None,
    eq: list[list[int]] | None = None,
    limits: bool = True,
    **kwargs: object,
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
        **kwargs,  # type: ignore[arg-type]
    )


def random_problem(
    seed: int,
    sizes: tuple[int, ...],
    dim: int,
    *,
    v_scale: float = 0.1,
    stops: list[list[bool]] | None = None,
    **kwargs: object,
) -> TimingProblem:
    rng = np.random.default_rng(seed)
    return problem_of(
        [rng.normal(size=(n + 1, dim)) for n in sizes],
        v0=[list(v_scale * rng.normal(size=dim)) for _ in sizes],
        stops=stops,
        **kwargs,
    )


def arrival(sol: TimingSolution, j: int, lvl: int) -> float:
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
    return value


def rest_to_rest_time(length: float, v_max: float, a_max: float) -> float:
    """Minimum time of a straight rest-to-rest move (trapezoid or triangle profile)."""
    if length > v_max**2 / a_max:
        return length / v_max + v_max / a_max
    return 2.0 * np.sqrt(length / a_max)


def test_solution_quality_measures_every_constraint() -> None:
    problem = problem_of(
        [[[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]], [[0.0, 1.0], [1.0, 1.0]]],
        v0=[[0.1, 0.0], [0.0, 0.2]],
        stops=[[True, False], [False]],
        le=[[0, 0, 1, 0]],
        eq=[[0, 1, 1, 0]],
        gap=0.5,
        tau_max=5.0,
    )
    taus = [np.array([1.0, 1.0]), np.array([2.0])]
    vel, _ = optimal_velocities(problem, taus)
    good = TimingSolution(True, taus, vel, 0.0)
    value, violation = solution_quality(problem, good)
    assert violation <= 1e-15
    assert value == pytest.approx(total_objective(problem, taus, vel))

    def violation_of(taus: list[np.ndarray], vel: list[np.ndarray]) -> float:
        return solution_quality(problem, TimingSolution(True, taus, vel, 0.0))[1]

    assert violation_of([np.array([1.0, 1.5]), np.array([2.0])], vel) == pytest.approx(0.5)
    assert violation_of([np.array([1.8, 0.2]), np.array([2.0])], vel) == pytest.approx(0.3)
    assert violation_of([np.array([3.0, 3.0]), np.array([6.0])], vel) == pytest.approx(1.0)
    for j, row, delta in ((0, 0, 0.25), (0, 1, 0.5), (0, 2, 0.125), (1, 1, 0.75)):
        bent = [v.copy() for v in vel]
        bent[j][row, 1] += delta
        assert violation_of(taus, bent) == pytest.approx(delta)
    with pytest.raises(TimingProblemError):
        violation_of(taus, [vel[0]])
    assert violation_of(taus, [v * np.nan for v in vel]) == float("inf")


def test_limits_are_validated_and_not_structural() -> None:
    base = problem_of([[[0.0, 0.0], [1.0, 0.0]]])
    other = replace(base, v_max=np.array([1.0, 2.0]), a_max=None)
    assert other.structure_key == base.structure_key
    np.testing.assert_array_equal(other.v_max, [1.0, 2.0])
    assert other.a_max is None
    with pytest.raises(ValueError, match="read-only"):
        other.v_max[0] = 3.0  # type: ignore[index]
    for bad in ([1.0], [1.0, 0.0], [1.0, np.inf]):
        with pytest.raises(TimingProblemError):
            replace(base, v_max=np.array(bad))
        with pytest.raises(TimingProblemError):
            replace(base, a_max=np.array(bad))


# ------------------------------------------------------------------- every backend: feasibility

FEASIBLE = {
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


@pytest.mark.parametrize("case", sorted(FEASIBLE))
def test_feasible_cases_satisfy_every_constraint(solver: TimingSolver, case: str) -> None:
    problem = FEASIBLE[case]()
    sol = solver.solve(problem)
    check_solution(problem, sol)
    assert constraint_violation(problem, stack_taus(problem, sol.taus)) <= FEAS


def test_all_idle(solver: TimingSolver) -> None:
    problem = problem_of([[[0.0, 1.0]], [[2.0, 0.0]]], v0=[[0.1, 0.0], [0.0, 0.0]])
    sol = solver.solve(problem)
    check_solution(problem, sol)
    assert sol.objective == 0.0


INFEASIBLE = {
    "le-cycle-with-gap": ((2, 2), {"le": [[0, 0, 1, 0], [1, 0, 0, 0]], "gap": 0.5}),
    "eq-against-le": ((2, 2), {"le": [[0, 1, 1, 0]], "eq": [[0, 1, 1, 0]], "gap": 0.2}),
    "eq-against-tau-bounds": ((1, 3), {"eq": [[0, 0, 1, 2]], "tau_min": 0.5, "tau_max": 1.0}),
    "same-agent-backwards": ((3,), {"le": [[0, 2, 0, 0]]}),
}


@pytest.mark.parametrize("case", sorted(INFEASIBLE))
def test_infeasible_rows_fail_without_exception(solver: TimingSolver, case: str) -> None:
    sizes, kwargs = INFEASIBLE[case]
    problem = random_problem(7, sizes, 2, **kwargs)  # type: ignore[arg-type]
    sol = solver.solve(problem)
    assert not sol.success
    assert [t.shape for t in sol.taus] == [(n,) for n in sizes]
    assert [v.shape for v in sol.velocities] == [(n + 1, 2) for n in sizes]


def test_non_finite_input_fails_without_exception(solver: TimingSolver) -> None:
    problem = problem_of([[[0.0, 0.0], [np.nan, 1.0]]])
    sol = solver.solve(problem)
    assert not sol.success


# ----------------------------------------------------------------------- "paper": closed forms


@pytest.mark.parametrize(("length", "weight"), [(1.0, 1.0), (2.5, 0.3), (0.2, 4.0)])
def test_paper_single_segment_closed_form(
    paper: TimingSolver, length: float, weight: float
) -> None:
    problem = problem_of([[[0.0], [length]]], accel_weight=weight)
    sol = paper.solve(problem)
    value = check_solution(problem, sol)
    tau = (36.0 * weight * length**2) ** 0.25
    assert sol.taus[0][0] == pytest.approx(tau, rel=1e-5)
    assert value == pytest.approx(tau + weight * 12.0 * length**2 / tau**3, rel=1e-9)


def test_paper_eq_row_closed_form(paper: TimingSolver) -> None:
    """Two rest-to-rest segments that must end together: ``2 - 36 w (L0^2 + L1^2) / t^4 = 0``."""
    weight = 0.7
    problem = problem_of(
        [[[0.0, 0.0], [1.0, 0.0]], [[0.0, 1.0], [0.0, 3.0]]],
        eq=[[0, 0, 1, 0]],
        accel_weight=weight,
    )
    sol = paper.solve(problem)
    value = check_solution(problem, sol)
    squares = 1.0**2 + 2.0**2
    t = (18.0 * weight * squares) ** 0.25
    for j in range(2):
        assert sol.taus[j][0] == pytest.approx(t, rel=1e-5)
    assert value == pytest.approx(2.0 * t + 12.0 * weight * squares / t**3, rel=1e-9)


def test_paper_symmetric_agents_with_eq_rows(paper: TimingSolver) -> None:
    """Mirror-image agents tied at both waypoints: identical taus, mirrored velocities."""
    path = np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 0.0]])
    mirror = path * np.array([1.0, -1.0])
    problem = problem_of(
        [path, mirror], v0=[[0.2, 0.1], [0.2, -0.1]], eq=[[0, 0, 1, 0], [0, 1, 1, 1]]
    )
    sol = paper.solve(problem)
    check_solution(problem, sol)
    np.testing.assert_allclose(sol.taus[0], sol.taus[1], rtol=1e-6)
    np.testing.assert_allclose(sol.velocities[0], sol.velocities[1] * [1.0, -1.0], atol=1e-6)
    # Each agent alone has the same problem, so the eq rows cost nothing.
    alone = paper.solve(problem_of([path], v0=[[0.2, 0.1]]))
    np.testing.assert_allclose(sol.taus[0], alone.taus[0], rtol=1e-5)


@pytest.mark.parametrize("gap", [0.0, 0.8])
def test_paper_le_row_with_active_gap(paper: TimingSolver, gap: float) -> None:
    """Agent 1 (short move) must arrive ``gap`` after agent 0 (long move): the row binds."""
    weight, l0, l1 = 1.0, 2.0, 0.3
    problem = problem_of(
        [[[0.0, 0.0], [l0, 0.0]], [[0.0, 1.0], [l1, 1.0]]],
        le=[[0, 0, 1, 0]],
        gap=gap,
        accel_weight=weight,
    )
    sol = paper.solve(problem)
    value = check_solution(problem, sol)

    def slope(t0: float) -> float:  # d/dt0 of J(t0, t0 + gap)
        return 2.0 - 36.0 * weight * (l0**2 / t0**4 + l1**2 / (t0 + gap) ** 4)

    t0 = brentq(slope, 0.1, 10.0, xtol=1e-14)
    assert sol.taus[0][0] == pytest.approx(t0, rel=1e-5)
    assert arrival(sol, 0, 0) + gap == pytest.approx(arrival(sol, 1, 0), abs=1e-7)
    expected = t0 + 12 * weight * l0**2 / t0**3 + (t0 + gap) + 12 * weight * l1**2 / (t0 + gap) ** 3
    assert value == pytest.approx(expected, rel=1e-9)


# ------------------------------------------------------------- "paper": brute-force joint solve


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
            total += problem.accel_weight * float(
                np.sum(
                    segment_acceleration_cost(
                        np.diff(p, axis=0), taus[j], vel[j][:-1], vel[j][1:], problem.dim_weights
                    )
                )
            )
        return total

    def times(z: np.ndarray, j: int, lvl: int) -> float:
        return float(np.sum(unpack(z)[0][j][: lvl + 1]))

    cons = [
        {
            "type": "ineq",
            "fun": lambda z, r=r: times(z, r[2], r[3]) - times(z, r[0], r[1]) - problem.gap,
        }
        for r in problem.le
    ] + [
        {"type": "eq", "fun": lambda z, r=r: times(z, r[0], r[1]) - times(z, r[2], r[3])}
        for r in problem.eq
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
        taus, _ = unpack(res.x)
        sol = TimingSolution(True, taus, unpack(res.x)[1], float(res.fun))
        if res.success and solution_quality(problem, sol)[1] <= 1e-8 and res.fun < best:
            best, best_taus = float(res.fun), res.x[:n_tau].copy()
    assert np.isfinite(best), "the reference found no feasible point"
    return best, best_taus


BRUTE = {
    "2x2-le-gap": ((2, 2), {"le": [[0, 1, 1, 0]], "gap": 0.3}),
    "2x3-eq-stop": (
        (3, 2),
        {"eq": [[0, 2, 1, 1]], "stops": [[False, True, False], [False, False]]},
    ),
}


@pytest.mark.parametrize("case", sorted(BRUTE))
def test_paper_matches_brute_force(paper: TimingSolver, case: str) -> None:
    sizes, kwargs = BRUTE[case]
    problem = random_problem(sum(map(ord, case)), sizes, 2, v_scale=0.3, **kwargs)  # type: ignore[arg-type]
    sol = paper.solve(problem)
    value = check_solution(problem, sol)
    assert value == pytest.approx(brute_force(problem)[0], rel=1e-6)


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


def test_paper_matches_brute_force_on_a_larger_case(paper: TimingSolver) -> None:
    problem = larger_problem()
    sol = paper.solve(problem)
    value = check_solution(problem, sol)
    best, taus = larger_reference()
    assert value == pytest.approx(best, rel=1e-8)
    np.testing.assert_allclose(stack_taus(problem, sol.taus), taus, rtol=1e-5)


def test_paper_warm_start_reaches_the_same_optimum(paper: TimingSolver) -> None:
    problem = random_problem(12, (3, 3), 3, v_scale=0.3, eq=[[0, 2, 1, 2]], le=[[0, 0, 1, 1]])
    cold = paper.solve(problem)
    check_solution(problem, cold)
    rng = np.random.default_rng(1)
    init = tuple(t * rng.uniform(0.7, 1.3, t.size) for t in cold.taus)
    warm = paper.solve(replace(problem, tau_init=init))
    check_solution(problem, warm)
    assert warm.objective == pytest.approx(cold.objective, rel=1e-9)


# ------------------------------------------------------------------ "time_optimal": known times


@pytest.mark.parametrize(
    ("length", "v_max", "a_max"),
    [(2.0, 0.5, 2.5), (0.05, 0.5, 2.5), (1.0, 1.5, 8.0), (0.3, 1.0, 0.5)],
)
def test_time_optimal_rest_to_rest_segment(
    time_optimal: TimingSolver, length: float, v_max: float, a_max: float
) -> None:
    problem = problem_of([[[0.0], [length]]], v_max=[v_max], a_max=[a_max], tau_min=0.01)
    sol = time_optimal.solve(problem)
    check_solution(problem, sol)
    assert sol.taus[0][0] == pytest.approx(rest_to_rest_time(length, v_max, a_max), rel=0.02)


def test_time_optimal_diagonal_segment_per_axis_limits(time_optimal: TimingSolver) -> None:
    """Along ``u = (0.6, 0.8)`` the limits that bind are ``min_k v_k / |u_k|`` (same for a)."""
    v_lim, a_lim = np.array([0.5, 0.6]), np.array([2.5, 1.0])
    problem = problem_of([[[0.0, 0.0], [1.2, 1.6]]], v_max=v_lim, a_max=a_lim)
    sol = time_optimal.solve(problem)
    check_solution(problem, sol)
    u = np.array([0.6, 0.8])
    expected = rest_to_rest_time(2.0, float(np.min(v_lim / u)), float(np.min(a_lim / u)))
    assert sol.taus[0][0] == pytest.approx(expected, rel=0.02)


def test_time_optimal_eq_row_waits_for_the_slower_agent(time_optimal: TimingSolver) -> None:
    problem = problem_of([[[0.0], [2.0]], [[5.0], [5.4]]], eq=[[0, 0, 1, 0]])
    sol = time_optimal.solve(problem)
    check_solution(problem, sol)
    slow = rest_to_rest_time(2.0, 0.5, 2.5)
    assert sol.taus[0][0] == pytest.approx(slow, rel=0.02)
    assert sol.taus[1][0] == pytest.approx(sol.taus[0][0], abs=1e-9)


def test_time_optimal_le_row_adds_the_gap(time_optimal: TimingSolver) -> None:
    problem = problem_of([[[0.0], [2.0]], [[5.0], [5.4]]], le=[[0, 0, 1, 0]], gap=0.7)
    sol = time_optimal.solve(problem)
    check_solution(problem, sol)
    assert sol.taus[0][0] == pytest.approx(rest_to_rest_time(2.0, 0.5, 2.5), rel=0.02)
    assert arrival(sol, 1, 0) == pytest.approx(arrival(sol, 0, 0) + 0.7, abs=1e-6)


def test_time_optimal_rows_hold_exactly_and_limits_hold_at_knots(
    time_optimal: TimingSolver,
) -> None:
    v_lim = np.array([0.5, 0.4, 0.8])
    problem = random_problem(
        21,
        (4, 3),
        3,
        stops=[[False, True, False, False], [False, False, False]],
        le=[[0, 0, 1, 1], [1, 1, 0, 2]],
        eq=[[0, 3, 1, 2]],
        gap=0.25,
        v_max=v_lim,
    )
    sol = time_optimal.solve(problem)
    check_solution(problem, sol)
    for ja, la, jb, lb in problem.le:
        assert arrival(sol, ja, la) + problem.gap <= arrival(sol, jb, lb) + 1e-6
    for ja, la, jb, lb in problem.eq:
        assert arrival(sol, ja, la) == pytest.approx(arrival(sol, jb, lb), abs=1e-6)
    for vel in sol.velocities:
        assert np.all(np.abs(vel[1:]) <= v_lim * (1.0 + 1e-9))
    # Synchronisation only ever slows segments down.
    for taus, mins in zip(sol.taus, sol.info["min_taus"], strict=True):
        assert np.all(taus >= np.maximum(mins, problem.tau_min) - 1e-9)


def test_time_optimal_fast_start_keeps_v0(time_optimal: TimingSolver) -> None:
    """A start faster than the limits: the solve succeeds and row 0 is still ``v0``."""
    problem = problem_of([[[0.0, 0.0], [1.0, 0.0], [1.5, 0.5]]], v0=[[0.9, 0.0]])
    sol = time_optimal.solve(problem)
    check_solution(problem, sol)
    assert np.all(np.abs(sol.velocities[0][1:]) <= 0.5 * (1.0 + 1e-9))

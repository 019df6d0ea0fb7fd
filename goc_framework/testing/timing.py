"""The timing-slot suite: a backend on problems with known answers (:mod:`.timing_problems`).

Every backend: on every feasible case :func:`~.timing_problems.check_solution` holds (a
violation ``<= 1e-6`` of tau bounds, le/eq rows, ``V(0) = v0``, rest at stops and ends, and
the reported objective); infeasible rows and non-finite input give ``success=False`` without
an exception. A ``"paper"`` backend meets the closed forms and the brute-force joint solve;
a ``"time_optimal"`` one the known minimum times and synchronisation by the rows.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from scipy.optimize import brentq

from goc_framework import registry
from goc_framework.planning.problems.timing import constraint_violation, stack_taus
from goc_framework.planning.slots import TimingSolver
from goc_framework.testing import timing_problems as tp
from goc_framework.testing.backends import Backend, resolve
from goc_framework.testing.suites import suite_class

_CACHE: dict[Backend, TimingSolver] = {}


def instance(backend: Backend) -> TimingSolver:
    """One solver per backend for the whole session (backends may cache structures)."""
    if backend not in _CACHE:
        made = backend.make()
        assert isinstance(made, TimingSolver), f"{backend.name} is not a TimingSolver"
        _CACHE[backend] = made
    return _CACHE[backend]


class TimingChecks:
    """Checks of every timing backend (a ``backend`` fixture)."""

    @pytest.fixture
    def solver(self, backend: Backend) -> TimingSolver:
        """The backend's session-wide instance."""
        return instance(backend)

    def test_backend_declares_a_known_objective(
        self, solver: TimingSolver, backend: Backend
    ) -> None:
        """``objective`` is ``paper`` or ``time_optimal``; ``name`` is the registered one."""
        assert tp.objective_of(solver) in tp.OBJECTIVES
        if backend.entry is not None:
            assert solver.name == backend.entry

    @pytest.mark.parametrize("case", sorted(tp.FEASIBLE))
    def test_feasible_cases_satisfy_every_constraint(self, solver: TimingSolver, case: str) -> None:
        """Every constraint within 1e-6 and the objective as reported."""
        problem = tp.FEASIBLE[case]()
        sol = solver.solve(problem)
        tp.check_solution(problem, sol)
        assert constraint_violation(problem, stack_taus(problem, sol.taus)) <= tp.FEAS

    def test_all_idle(self, solver: TimingSolver) -> None:
        """Agents without segments: success with objective 0."""
        problem = tp.problem_of([[[0.0, 1.0]], [[2.0, 0.0]]], v0=[[0.1, 0.0], [0.0, 0.0]])
        sol = solver.solve(problem)
        tp.check_solution(problem, sol)
        assert sol.objective == 0.0

    @pytest.mark.parametrize("case", sorted(tp.INFEASIBLE))
    def test_infeasible_rows_fail_without_exception(self, solver: TimingSolver, case: str) -> None:
        """``success=False`` with arrays of the right shapes."""
        sizes, kwargs = tp.INFEASIBLE[case]
        problem = tp.random_problem(7, sizes, 2, **kwargs)
        sol = solver.solve(problem)
        assert not sol.success
        assert [t.shape for t in sol.taus] == [(n,) for n in sizes]
        assert [v.shape for v in sol.velocities] == [(n + 1, 2) for n in sizes]

    def test_non_finite_input_fails_without_exception(self, solver: TimingSolver) -> None:
        """A NaN waypoint: ``success=False``."""
        problem = tp.problem_of([[[0.0, 0.0], [np.nan, 1.0]]])
        sol = solver.solve(problem)
        assert not sol.success


class PaperChecks:
    """Checks of backends minimising ``sum tau + accel_weight * cost`` (a ``paper`` fixture)."""

    @pytest.fixture
    def paper(self, request: pytest.FixtureRequest) -> TimingSolver:
        """The session-wide instance of a backend declaring ``objective = "paper"``."""
        return instance(request.param)

    @pytest.mark.parametrize(("length", "weight"), [(1.0, 1.0), (2.5, 0.3), (0.2, 4.0)])
    def test_paper_single_segment_closed_form(
        self, paper: TimingSolver, length: float, weight: float
    ) -> None:
        """``tau* = (36 w L^2)^(1/4)``."""
        problem = tp.problem_of([[[0.0], [length]]], accel_weight=weight)
        sol = paper.solve(problem)
        value = tp.check_solution(problem, sol)
        tau = (36.0 * weight * length**2) ** 0.25
        assert sol.taus[0][0] == pytest.approx(tau, rel=1e-5)
        assert value == pytest.approx(tau + weight * 12.0 * length**2 / tau**3, rel=1e-9)

    def test_paper_eq_row_closed_form(self, paper: TimingSolver) -> None:
        """Two rest-to-rest segments ending together: ``2 - 36 w (L0^2 + L1^2) / t^4 = 0``."""
        weight = 0.7
        problem = tp.problem_of(
            [[[0.0, 0.0], [1.0, 0.0]], [[0.0, 1.0], [0.0, 3.0]]],
            eq=[[0, 0, 1, 0]],
            accel_weight=weight,
        )
        sol = paper.solve(problem)
        value = tp.check_solution(problem, sol)
        squares = 1.0**2 + 2.0**2
        t = (18.0 * weight * squares) ** 0.25
        for j in range(2):
            assert sol.taus[j][0] == pytest.approx(t, rel=1e-5)
        assert value == pytest.approx(2.0 * t + 12.0 * weight * squares / t**3, rel=1e-9)

    def test_paper_symmetric_agents_with_eq_rows(self, paper: TimingSolver) -> None:
        """Mirror-image agents tied at both waypoints: identical taus, mirrored velocities."""
        path = np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 0.0]])
        mirror = path * np.array([1.0, -1.0])
        problem = tp.problem_of(
            [path, mirror], v0=[[0.2, 0.1], [0.2, -0.1]], eq=[[0, 0, 1, 0], [0, 1, 1, 1]]
        )
        sol = paper.solve(problem)
        tp.check_solution(problem, sol)
        np.testing.assert_allclose(sol.taus[0], sol.taus[1], rtol=1e-6)
        np.testing.assert_allclose(sol.velocities[0], sol.velocities[1] * [1.0, -1.0], atol=1e-6)
        # Each agent alone has the same problem, so the eq rows cost nothing.
        alone = paper.solve(tp.problem_of([path], v0=[[0.2, 0.1]]))
        np.testing.assert_allclose(sol.taus[0], alone.taus[0], rtol=1e-5)

    @pytest.mark.parametrize("gap", [0.0, 0.8])
    def test_paper_le_row_with_active_gap(self, paper: TimingSolver, gap: float) -> None:
        """Agent 1 (short move) must arrive ``gap`` after agent 0 (long move): the row binds."""
        weight, l0, l1 = 1.0, 2.0, 0.3
        problem = tp.problem_of(
            [[[0.0, 0.0], [l0, 0.0]], [[0.0, 1.0], [l1, 1.0]]],
            le=[[0, 0, 1, 0]],
            gap=gap,
            accel_weight=weight,
        )
        sol = paper.solve(problem)
        value = tp.check_solution(problem, sol)

        def slope(t0: float) -> float:  # d/dt0 of J(t0, t0 + gap)
            return 2.0 - 36.0 * weight * (l0**2 / t0**4 + l1**2 / (t0 + gap) ** 4)

        t0 = float(brentq(slope, 0.1, 10.0, xtol=1e-14))
        assert sol.taus[0][0] == pytest.approx(t0, rel=1e-5)
        assert tp.arrival(sol, 0, 0) + gap == pytest.approx(tp.arrival(sol, 1, 0), abs=1e-7)
        t1 = t0 + gap
        expected = t0 + 12 * weight * l0**2 / t0**3 + t1 + 12 * weight * l1**2 / t1**3
        assert value == pytest.approx(expected, rel=1e-9)

    @pytest.mark.parametrize("case", sorted(tp.BRUTE))
    def test_paper_matches_brute_force(self, paper: TimingSolver, case: str) -> None:
        """The objective of the independent joint solve, within 1e-6 relative."""
        problem = tp.brute_case(case)
        sol = paper.solve(problem)
        value = tp.check_solution(problem, sol)
        assert value == pytest.approx(tp.brute_reference(case), rel=1e-6)

    def test_paper_matches_brute_force_on_a_larger_case(self, paper: TimingSolver) -> None:
        """Two agents, four 4-D segments each, rows and a stop: objective and taus."""
        problem = tp.larger_problem()
        sol = paper.solve(problem)
        value = tp.check_solution(problem, sol)
        best, taus = tp.larger_reference()
        assert value == pytest.approx(best, rel=1e-8)
        np.testing.assert_allclose(stack_taus(problem, sol.taus), taus, rtol=1e-5)

    def test_paper_warm_start_reaches_the_same_optimum(self, paper: TimingSolver) -> None:
        """``tau_init`` 30 % off the optimum: the same objective."""
        problem = tp.random_problem(
            12, (3, 3), 3, v_scale=0.3, eq=[[0, 2, 1, 2]], le=[[0, 0, 1, 1]]
        )
        cold = paper.solve(problem)
        tp.check_solution(problem, cold)
        rng = np.random.default_rng(1)
        init = tuple(t * rng.uniform(0.7, 1.3, t.size) for t in cold.taus)
        warm = paper.solve(replace(problem, tau_init=init))
        tp.check_solution(problem, warm)
        assert warm.objective == pytest.approx(cold.objective, rel=1e-9)


class TimeOptimalChecks:
    """Checks of minimum-time backends under velocity and acceleration limits."""

    @pytest.fixture
    def time_optimal(self, request: pytest.FixtureRequest) -> TimingSolver:
        """The session-wide instance of a backend declaring ``objective = "time_optimal"``."""
        return instance(request.param)

    @pytest.mark.parametrize(
        ("length", "v_max", "a_max"),
        [(2.0, 0.5, 2.5), (0.05, 0.5, 2.5), (1.0, 1.5, 8.0), (0.3, 1.0, 0.5)],
    )
    def test_time_optimal_rest_to_rest_segment(
        self, time_optimal: TimingSolver, length: float, v_max: float, a_max: float
    ) -> None:
        """The trapezoid or triangle time, within 2 %."""
        problem = tp.problem_of([[[0.0], [length]]], v_max=[v_max], a_max=[a_max], tau_min=0.01)
        sol = time_optimal.solve(problem)
        tp.check_solution(problem, sol)
        expected = tp.rest_to_rest_time(length, v_max, a_max)
        assert sol.taus[0][0] == pytest.approx(expected, rel=0.02)

    def test_time_optimal_diagonal_segment_per_axis_limits(
        self, time_optimal: TimingSolver
    ) -> None:
        """Along ``u = (0.6, 0.8)`` the limits that bind are ``min_k v_k / |u_k|`` (same for a)."""
        v_lim, a_lim = np.array([0.5, 0.6]), np.array([2.5, 1.0])
        problem = tp.problem_of([[[0.0, 0.0], [1.2, 1.6]]], v_max=v_lim, a_max=a_lim)
        sol = time_optimal.solve(problem)
        tp.check_solution(problem, sol)
        u = np.array([0.6, 0.8])
        expected = tp.rest_to_rest_time(2.0, float(np.min(v_lim / u)), float(np.min(a_lim / u)))
        assert sol.taus[0][0] == pytest.approx(expected, rel=0.02)

    def test_time_optimal_eq_row_waits_for_the_slower_agent(
        self, time_optimal: TimingSolver
    ) -> None:
        """An eq row: both take the slower agent's time."""
        problem = tp.problem_of([[[0.0], [2.0]], [[5.0], [5.4]]], eq=[[0, 0, 1, 0]])
        sol = time_optimal.solve(problem)
        tp.check_solution(problem, sol)
        slow = tp.rest_to_rest_time(2.0, 0.5, 2.5)
        assert sol.taus[0][0] == pytest.approx(slow, rel=0.02)
        assert sol.taus[1][0] == pytest.approx(sol.taus[0][0], abs=1e-9)

    def test_time_optimal_le_row_adds_the_gap(self, time_optimal: TimingSolver) -> None:
        """An le row with gap: the second agent arrives exactly ``gap`` later."""
        problem = tp.problem_of([[[0.0], [2.0]], [[5.0], [5.4]]], le=[[0, 0, 1, 0]], gap=0.7)
        sol = time_optimal.solve(problem)
        tp.check_solution(problem, sol)
        assert sol.taus[0][0] == pytest.approx(tp.rest_to_rest_time(2.0, 0.5, 2.5), rel=0.02)
        assert tp.arrival(sol, 1, 0) == pytest.approx(tp.arrival(sol, 0, 0) + 0.7, abs=1e-6)

    def test_time_optimal_rows_hold_exactly_and_limits_hold_at_knots(
        self, time_optimal: TimingSolver
    ) -> None:
        """Rows to 1e-6, ``|V| <= v_max`` at the knots, synchronisation only slows down."""
        v_lim = np.array([0.5, 0.4, 0.8])
        problem = tp.random_problem(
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
        tp.check_solution(problem, sol)
        for ja, la, jb, lb in problem.le:
            assert tp.arrival(sol, ja, la) + problem.gap <= tp.arrival(sol, jb, lb) + 1e-6
        for ja, la, jb, lb in problem.eq:
            assert tp.arrival(sol, ja, la) == pytest.approx(tp.arrival(sol, jb, lb), abs=1e-6)
        for vel in sol.velocities:
            assert np.all(np.abs(vel[1:]) <= v_lim * (1.0 + 1e-9))
        # Synchronisation only ever slows segments down.
        for taus, mins in zip(sol.taus, sol.info["min_taus"], strict=True):
            assert np.all(taus >= np.maximum(mins, problem.tau_min) - 1e-9)

    def test_time_optimal_fast_start_keeps_v0(self, time_optimal: TimingSolver) -> None:
        """A start faster than the limits: the solve succeeds and row 0 is still ``v0``."""
        problem = tp.problem_of([[[0.0, 0.0], [1.0, 0.0], [1.5, 0.5]]], v0=[[0.9, 0.0]])
        sol = time_optimal.solve(problem)
        tp.check_solution(problem, sol)
        assert np.all(np.abs(sol.velocities[0][1:]) <= 0.5 * (1.0 + 1e-9))


def declared(backend: Backend) -> str | None:
    """The objective ``backend`` declares, ``None`` when that cannot be told (it fails to load).

    A registered backend's class is imported (not instantiated); one built in code is
    instantiated once (its :attr:`Backend.declared`, when set, is taken as it is).
    """
    if backend.declared is not None:
        return backend.declared
    try:
        if backend.entry is not None:
            return tp.objective_of(registry.load("timing", backend.entry))
        return tp.objective_of(backend.factory())
    except Exception:  # reported by the tests, which instantiate it
        return None


def _by_objective(backends: Iterable[Backend]) -> tuple[tuple[type, ...], dict[str, list[Backend]]]:
    """The check classes the backends need and the backends of each objective's fixture."""
    known = {b: declared(b) for b in backends}
    bases: list[type] = []
    subsets: dict[str, list[Backend]] = {}
    for objective, checks in (("paper", PaperChecks), ("time_optimal", TimeOptimalChecks)):
        chosen = [b for b, d in known.items() if d in (objective, None)]
        if chosen:
            bases.append(checks)
            subsets[objective] = chosen
    return tuple(bases), subsets


def timing_suite(
    *names: str | Backend,
    factory: Callable[[], TimingSolver] | None = None,
    objective: str | None = None,
    **params: Any,
) -> type:
    """The timing suite as a pytest class, for registered backends or a factory.

    ``TestVarpro = timing_suite("varpro")``; ``timing_suite(factory=MySolver)``; the
    objective-specific checks run on the backends that declare that objective (class
    attribute ``objective``: ``"paper"``, the default, or ``"time_optimal"``).

    Args:
        *names: Registered names (``goc_framework.timing_solvers``) or ready backends.
        factory: Builds the solver under test (one instance for the session).
        objective: What the factory's solver optimises, when it should not be built at
            collection time to ask it.
        **params: Constructor keywords of the one registered backend.

    Returns:
        A class to bind to a ``Test*`` name in a test module.
    """
    backends = resolve("timing", names, factory, params)
    if objective is not None:
        backends = [replace(b, declared=objective) for b in backends]
    bases, subsets = _by_objective(backends)
    return suite_class("TimingSuite", (TimingChecks, *bases), backends, subsets)

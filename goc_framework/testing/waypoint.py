"""The waypoint-slot suite: a backend on problems with known answers (:mod:`.waypoint_problems`).

On every reference problem a backend (default settings unless given) must return
``success=True`` at a point that is feasible (``violation <= 1e-4``) and optimal (objective
within ``1e-5`` of the closed-form optimum, or within ``1e-4`` relative of the tight
block-stacking reference); report failure on an infeasible problem; warm-start from its own
solution; and, through ``solve_until``, stop at a deadline already past and resume to the
optimum, or change nothing with a deadline far ahead.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from goc_framework.planning.slots import WaypointSolver
from goc_framework.testing import waypoint_problems as wp
from goc_framework.testing.backends import Backend, resolve
from goc_framework.testing.suites import suite_class


class WaypointChecks:
    """The checks; :func:`waypoint_suite` binds them to backends (a ``backend`` fixture)."""

    @pytest.fixture
    def solver(self, backend: Backend) -> WaypointSolver:
        """A fresh instance of the backend."""
        made = backend.make()
        assert isinstance(made, WaypointSolver), f"{backend.name} is not a WaypointSolver"
        if backend.entry is not None:
            assert made.name == backend.entry
        return made

    @pytest.mark.parametrize("case", list(wp.KNOWN))
    def test_known_optimum(self, solver: WaypointSolver, case: str) -> None:
        """Feasible and optimal on each small problem with a closed-form optimum."""
        known = wp.KNOWN[case]()
        prob = known.problem
        # the reference answer itself is feasible and has the stated objective
        assert prob.violation(known.w_star) <= 1e-9
        assert prob.objective(known.w_star) == pytest.approx(known.f_star, abs=1e-12)
        sol = solver.solve(prob, prob.w_guess)
        assert sol.success, sol.info
        assert prob.violation(sol.w) <= wp.FEAS
        assert abs(prob.objective(sol.w) - known.f_star) <= wp.OPT_ABS
        assert sol.objective == pytest.approx(prob.objective(sol.w), abs=1e-12)
        mask = known.check if known.check is not None else np.ones(prob.n, bool)
        np.testing.assert_allclose(sol.w[mask], known.w_star[mask], atol=1e-3)

    @pytest.mark.parametrize("name", wp.SCENES)
    @pytest.mark.parametrize("assign", wp.ASSIGNMENTS, ids=lambda a: "".join(map(str, a)))
    def test_block_stacking_matches_reference(
        self, solver: WaypointSolver, name: str, assign: tuple[int, ...]
    ) -> None:
        """Feasible and within 1e-4 relative of the tight SLSQP reference."""
        prob = wp.stacking(name, assign)
        f_ref = wp.reference(name, assign)
        sol = solver.solve(prob, prob.w_guess)
        assert sol.success, sol.info
        assert prob.violation(sol.w) <= wp.FEAS
        assert abs(prob.objective(sol.w) - f_ref) <= wp.OPT_REL * abs(f_ref)

    def test_infeasible_problem_reports_failure(self, solver: WaypointSolver) -> None:
        """An out-of-reach block: ``success=False`` and the true violation of ``w``."""
        prob = wp.out_of_reach()
        sol = solver.solve(prob, prob.w_guess)
        assert not sol.success
        assert sol.w.shape == (prob.n,)
        assert sol.violation == pytest.approx(prob.violation(sol.w), abs=1e-12)
        assert sol.violation > wp.FEAS

    @pytest.mark.parametrize("case", list(wp.WARM))
    def test_warm_start_from_solution(self, solver: WaypointSolver, case: str) -> None:
        """From its own solution: no more iterations, the same point."""
        prob = wp.WARM[case]()
        cold = solver.solve(prob, prob.w_guess)
        assert cold.success
        warm = solver.solve(prob, cold.w.copy())
        assert warm.success
        assert warm.iterations <= cold.iterations
        assert abs(warm.objective - cold.objective) <= wp.OPT_ABS
        np.testing.assert_allclose(warm.w, cold.w, atol=1e-4)

    @pytest.mark.parametrize("name", wp.SCENES)
    def test_a_solve_stopped_at_deadlines_resumes_to_the_optimum(
        self, solver: WaypointSolver, name: str
    ) -> None:
        """A deadline already past, call after call, ends where one whole solve ends."""
        # a backend that can stop runs one iteration per call; resumed from its last
        # iterate call after call it must end where one whole solve ends
        prob = wp.stacking(name, (0, 1, 0))
        f_ref = wp.reference(name, (0, 1, 0))
        w, calls, sol = prob.w_guess.copy(), 0, None
        while calls < 500:
            calls += 1
            sol = solver.solve_until(prob, w, time.thread_time() - 1.0)
            assert sol.w.shape == (prob.n,)
            if sol.finished:
                break
            assert sol.iterations >= 1, "every call makes progress"
            w = sol.w
        assert sol is not None and sol.finished, f"still unfinished after {calls} calls"
        assert sol.success, sol.info
        assert prob.violation(sol.w) <= wp.FEAS
        assert abs(prob.objective(sol.w) - f_ref) <= wp.OPT_REL * abs(f_ref)

    def test_a_deadline_far_ahead_changes_nothing(self, solver: WaypointSolver) -> None:
        """``solve_until`` with an hour to go ends where ``solve`` does."""
        prob = wp.stacking("jittered", (1, 0, 1))
        whole = solver.solve(prob, prob.w_guess)
        until = solver.solve_until(prob, prob.w_guess, time.thread_time() + 3600.0)
        # (backends may warm-start their second call: the same point, not the same iterations)
        assert until.finished and whole.finished and until.success
        assert abs(until.objective - whole.objective) <= wp.OPT_ABS
        np.testing.assert_allclose(until.w, whole.w, atol=1e-4)


def waypoint_suite(
    *names: str | Backend,
    factory: Callable[[], WaypointSolver] | None = None,
    **params: Any,
) -> type:
    """The waypoint suite as a pytest class, for registered backends or a factory.

    ``TestAuglag = waypoint_suite("auglag")`` in a test module runs every check on the
    backend registered as ``auglag``; ``waypoint_suite(factory=lambda: MySolver(tol=1e-8))``
    on one built in code; ``waypoint_suite(*installed("waypoint"))`` on every installed one.

    Args:
        *names: Registered names (``goc_framework.waypoint_solvers``) or ready
            :class:`~goc_framework.testing.backends.Backend` objects.
        factory: Builds the solver under test (a fresh one per test).
        **params: Constructor keywords of the one registered backend.

    Returns:
        A class to bind to a ``Test*`` name in a test module.
    """
    backends = resolve("waypoint", names, factory, params)
    return suite_class("WaypointSuite", (WaypointChecks,), backends)

"""Per-call limits of the waypoint SQP (``SqpWaypointSolver.solve_within``).

Counts (iterations, QP solves, elastic steps), never times, are asserted.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from goc_solvers.waypoint_sqp import SqpWaypointSolver
from test_waypoint_sqp_sparse import stacking_8x2

from goc_framework.errors import ConfigError
from goc_framework.planning.problems.waypoint import WaypointProblem
from goc_framework.planning.slots import SolveLimits, WaypointSolution
from goc_framework.testing import waypoint_problems as ref


def feasible() -> WaypointProblem:
    """A feasible problem that takes several iterations (n = 64, sparse QPs)."""
    return stacking_8x2()


def infeasible_problems() -> list[WaypointProblem]:
    """Locally infeasible problems: a block out of every reach, an arm across the table."""
    return [ref.out_of_reach(), stacking_8x2((0,) * 8)]


def same(a: WaypointSolution, b: WaypointSolution) -> None:
    """Identical solutions (bitwise ``w``, the same counts and status)."""
    np.testing.assert_array_equal(a.w, b.w)
    assert (a.success, a.iterations, a.finished) == (b.success, b.iterations, b.finished)
    assert a.objective == b.objective
    assert a.violation == b.violation
    assert a.info == b.info


def test_no_limits_is_solve() -> None:
    prob = feasible()
    solver = SqpWaypointSolver()
    same(solver.solve_within(prob, prob.w_guess, SolveLimits()), solver.solve(prob, prob.w_guess))


def test_a_deadline_alone_is_solve_until() -> None:
    prob = feasible()
    solver = SqpWaypointSolver()
    far = time.thread_time() + 1e6
    within = solver.solve_within(prob, prob.w_guess, SolveLimits(deadline=far))
    same(within, solver.solve_until(prob, prob.w_guess, far))
    same(within, solver.solve(prob, prob.w_guess))
    past = SolveLimits(deadline=time.thread_time() - 1.0)
    stopped = solver.solve_within(prob, prob.w_guess, past)
    assert stopped.iterations == 1
    assert stopped.info["status"] == "deadline"
    assert not stopped.finished


def test_max_iter_one_runs_one_iteration() -> None:
    prob = feasible()
    solver = SqpWaypointSolver()
    full = solver.solve(prob, prob.w_guess)
    assert full.iterations > 1
    sol = solver.solve_within(prob, prob.w_guess, SolveLimits(max_iter=1))
    assert sol.iterations == 1
    assert sol.info["status"] == "max_iter"
    assert sol.finished
    assert sol.info["qp_solves"] <= 2
    same(sol, SqpWaypointSolver(max_iter=1).solve(prob, prob.w_guess))


def test_max_iter_above_the_solvers_own_limit_keeps_it() -> None:
    prob = feasible()
    solver = SqpWaypointSolver(max_iter=2)
    sol = solver.solve_within(prob, prob.w_guess, SolveLimits(max_iter=100))
    same(sol, solver.solve(prob, prob.w_guess))
    assert sol.iterations == 2


@pytest.mark.parametrize("index", [0, 1])
def test_elastic_limit_stops_an_infeasible_problem_early(index: int) -> None:
    prob = infeasible_problems()[index]
    solver = SqpWaypointSolver()
    full = solver.solve(prob, prob.w_guess)
    assert not full.success
    assert full.info["elastic_steps"] > 2
    sol = solver.solve_within(prob, prob.w_guess, SolveLimits(elastic_limit=2))
    assert not sol.success
    assert sol.finished
    assert sol.info["status"] == "infeasible"
    assert sol.info["elastic_steps"] == 2
    assert sol.info["qp_solves"] < full.info["qp_solves"]
    assert sol.iterations <= 2


@pytest.mark.parametrize("limit", [1, 3])
def test_elastic_limit_leaves_a_feasible_solve_unchanged(limit: int) -> None:
    prob = feasible()
    solver = SqpWaypointSolver()
    plain = solver.solve(prob, prob.w_guess)
    assert plain.success
    assert plain.info["elastic_steps"] == 0
    same(solver.solve_within(prob, prob.w_guess, SolveLimits(elastic_limit=limit)), plain)


def test_elastic_limit_with_deadline_and_max_iter() -> None:
    prob = infeasible_problems()[1]
    solver = SqpWaypointSolver()
    limits = SolveLimits(deadline=time.thread_time() + 1e6, max_iter=10, elastic_limit=3)
    sol = solver.solve_within(prob, prob.w_guess, limits)
    assert sol.info["status"] == "infeasible"
    assert sol.info["elastic_steps"] == 3
    assert sol.finished


@pytest.mark.parametrize("field", ["max_iter", "elastic_limit"])
@pytest.mark.parametrize("value", [0, -1, 1.5, "x"])
def test_bad_limits_are_refused(field: str, value: object) -> None:
    prob = feasible()
    with pytest.raises(ConfigError, match=field):
        SqpWaypointSolver().solve_within(prob, prob.w_guess, SolveLimits(**{field: value}))

"""The horizon-slot suite: a backend on problems with known answers (:mod:`.horizon_problems`).

Every solution is checked for success, the known positions and objective (the backend's
``atol`` / ``rtol``), velocities consistent with its positions, and feasibility measured
from the problem alone (``feas``). Besides the known answers: one solver instance through a
receding-horizon sequence equals a fresh solver on every problem (in-place updates), a
failure returns the fallback trajectory and the solver recovers, and leaving out pairs that
cannot meet changes nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from goc_framework.planning.problems.horizon import (
    fallback_trajectory,
    pairs_in_range,
    solution_quality,
)
from goc_framework.planning.slots import HorizonSolver
from goc_framework.testing import horizon_problems as hp
from goc_framework.testing.backends import Backend, resolve
from goc_framework.testing.horizon_problems import DT, OPEN, D, make_problem
from goc_framework.testing.suites import suite_class


def solver_of(backend: Backend) -> HorizonSolver:
    """A fresh instance of ``backend``, checked to be a horizon solver."""
    made = backend.make()
    assert isinstance(made, HorizonSolver), f"{backend.name} is not a HorizonSolver"
    return made


class HorizonChecks:
    """The checks; :func:`horizon_suite` binds them to backends (a ``backend`` fixture)."""

    def test_backend_is_a_horizon_solver_named_like_its_entry_point(self, backend: Backend) -> None:
        """An instance of ``HorizonSolver`` whose ``name`` is its registered name."""
        solver = solver_of(backend)
        if backend.entry is not None:
            assert solver.name == backend.entry

    @pytest.mark.parametrize("num_agents", [1, 2, 3])
    def test_consistent_reference_is_tracked_exactly(
        self, backend: Backend, num_agents: int
    ) -> None:
        """A feasible, consistent reference is the answer (objective 0)."""
        h = 8
        q0 = hp.APART[:num_agents]
        velocity = np.array(
            [[0.1, -0.05, 0.02, 0.3], [-0.1, 0.05, 0.0, -0.2], [0.05, 0.1, 0.0, 0.1]]
        )[:num_agents]
        ref = q0[None] + DT * np.arange(1, h + 1)[:, None, None] * velocity[None]
        problem = make_problem(
            q0,
            ref,
            qd0=velocity,
            ref_vel=np.broadcast_to(velocity, ref.shape),
            v_max=np.full(D, 0.5),
            a_max=np.full(D, 2.0),
            lower=np.array([-1.0, -1.0, 0.1, -np.pi]),
            upper=np.array([1.0, 1.0, 1.0, np.pi]),
            min_distance=0.3,
        )
        solution = solver_of(backend).solve(problem)
        hp.check_solution(backend, problem, solution, ref, 0.0)
        atol = 2 * backend.atol / DT
        np.testing.assert_allclose(solution.velocities, problem.ref_vel, atol=atol)

    def test_active_velocity_limit_closed_form(self, backend: Backend) -> None:
        """Tracking only, free accelerations: each coordinate moves to its target at the limit."""
        # x_k = q0 + clip(R - q0, -k v dt, k v dt) minimises every term of the cost
        # separately and is feasible. The targets are reached within a step (not at its
        # end), so no limit is weakly active (degenerate).
        h = 10
        q0 = np.array([[0.1, -0.2, 0.3, 0.0]])
        target = np.array([0.43, -0.2, 0.3, -0.55])  # x reached at k = 7, theta at k = 6
        v_max = np.array([1.0, 1.0, 1.0, 2.0])
        problem = make_problem(
            q0, np.broadcast_to(target, (h, 1, D)), v_max=v_max, a_max=OPEN, w_vel=0.0, w_acc=0.0
        )
        reach = np.arange(1, h + 1)[:, None] * v_max * DT  # (H, d)
        expected = (q0 + np.clip(target - q0, -reach, reach))[:, None, :]
        assert np.sum(np.abs(hp.kinematics(problem, expected)[0]) >= v_max - 1e-12) == 6 + 5
        expected_objective = float(np.sum((expected - target) ** 2))
        assert expected_objective == pytest.approx(
            sum((0.33 - 0.05 * k) ** 2 for k in range(1, 7))
            + sum((0.55 - 0.1 * k) ** 2 for k in range(1, 6))
        )
        solution = solver_of(backend).solve(problem)
        hp.check_solution(backend, problem, solution, expected, expected_objective)

    def test_active_velocity_limit_matches_bounded_least_squares(self, backend: Backend) -> None:
        """One coordinate far ahead: the bounded least-squares answer in velocity increments."""
        h = 10
        q0 = np.array([[0.0, 0.1, 0.3, 0.0]])
        qd0 = np.array([[0.2, 0.0, 0.0, 0.0]])
        ref = np.broadcast_to(q0, (h, 1, D)).copy()
        ref[:, 0, 0] = 0.8  # far ahead in x: the velocity limit binds
        ref_vel = np.zeros((h, 1, D))
        ref_vel[:, 0, 0] = 0.1
        v_max = np.array([0.4, 1.0, 1.0, 1.0])
        problem = make_problem(q0, ref, qd0=qd0, ref_vel=ref_vel, v_max=v_max, a_max=OPEN)
        expected = np.broadcast_to(q0, (h, 1, D)).copy()
        expected[:, 0, 0] = hp.velocity_increment_lsq(problem, 0)
        v = hp.kinematics(problem, expected)[0][:, 0, 0]
        assert np.sum(v >= v_max[0] - 1e-9) >= 3  # the limit is active
        expected_objective = hp.modelled_cost(problem, expected, np.zeros(0))
        solution = solver_of(backend).solve(problem)
        hp.check_solution(backend, problem, solution, expected, expected_objective)

    def test_separation_projection_closed_form(self, backend: Backend) -> None:
        """Both references projected ``(d - g_k) / 2`` apart along the normal; no slack."""
        # Tracking only, no limits: each step is the projection of the two references onto
        # n . (x_0 - x_1) >= d. Its multiplier w_pos (d - g_k) is far below w_slack.
        h, d_min = 6, 0.3
        rng = np.random.default_rng(10)
        gap = np.linspace(0.05, 0.25, h)
        centre = rng.uniform(-0.2, 0.2, size=(h, D))
        ref = np.repeat(centre[:, None, :], 2, axis=1)
        ref[:, 0, 0] += gap / 2
        ref[:, 1, 0] -= gap / 2
        problem = make_problem(
            ref[0], ref, v_max=OPEN, a_max=OPEN, min_distance=d_min, w_pos=2.0, w_vel=0.0,
            w_acc=0.0,
        )  # fmt: skip
        normal = np.broadcast_to([1.0, 0.0, 0.0], (h, 3))
        np.testing.assert_allclose(problem.normals[:, 0], normal)
        expected = ref.copy()
        expected[:, 0, 0] += (d_min - gap) / 2
        expected[:, 1, 0] -= (d_min - gap) / 2
        expected_objective = float(np.sum(2.0 * 2 * ((d_min - gap) / 2) ** 2))
        solution = solver_of(backend).solve(problem)
        hp.check_solution(backend, problem, solution, expected, expected_objective)
        gaps = hp.separations(problem, solution.positions)[:, 0]
        np.testing.assert_allclose(gaps, d_min, atol=1e-6)

    def test_separation_with_slack_closed_form(self, backend: Backend) -> None:
        """Two agents too close at rest part at ``v_max``, the slack paying for the rest."""
        # 0.05 m apart, to stay put but keep 0.3 m: w_slack makes them part as fast as
        # v_max allows (0.05 m per step each) until the gap is met at k = 3, where each has
        # moved 0.125 m. Slack 0.15 at k = 1, 0.05 at k = 2, 0 after.
        h, d_min = 6, 0.3
        q0 = np.array([[0.0, 0.0, 0.3, 0.0], [0.05, 0.0, 0.3, 0.0]])
        problem = make_problem(
            q0,
            np.broadcast_to(q0, (h, 2, D)),
            v_max=np.full(D, 1.0),
            a_max=OPEN,
            min_distance=d_min,
            w_vel=0.0,
            w_acc=0.0,
        )
        normal = np.broadcast_to([-1.0, 0.0, 0.0], (h, 3))
        np.testing.assert_allclose(problem.normals[:, 0], normal)
        shift = np.minimum(DT * np.arange(1, h + 1), 0.125)
        expected = np.broadcast_to(q0, (h, 2, D)).copy()
        expected[:, 0, 0] -= shift
        expected[:, 1, 0] += shift
        slack = np.maximum(d_min - 0.05 - 2 * shift, 0.0)
        np.testing.assert_allclose(slack, [0.15, 0.05, 0, 0, 0, 0], atol=1e-15)
        expected_objective = float(
            problem.w_pos * 2 * np.sum(shift**2)
            + problem.w_slack * np.sum(slack)
            + 0.5 * problem.w_slack_quad * np.sum(slack**2)
        )
        solution = solver_of(backend).solve(problem)
        hp.check_solution(backend, problem, solution, expected, expected_objective)

    @pytest.mark.parametrize("seed", [0, 2])
    def test_matches_independent_dense_solve(self, backend: Backend, seed: int) -> None:
        """Random instances with every kind of row active: the certified dense QP's answer."""
        problem, expected, expected_objective = hp.dense_reference(seed)
        solution = solver_of(backend).solve(problem)
        hp.check_solution(backend, problem, solution, expected, expected_objective)

    def test_in_place_update_equals_fresh_solve(self, backend: Backend) -> None:
        """One instance through changing costs, bounds, normals, dt, rows: a fresh one's answers."""
        a, _, _ = hp.dense_reference(0)
        b = hp.random_instance(2)
        b_next = make_problem(
            b.q0 + 0.01,
            b.ref_pos + 0.01,
            qd0=b.qd0,
            ref_vel=b.ref_vel,
            v_max=b.v_max,
            a_max=b.a_max,
            lower=b.lower,
            upper=b.upper,
            min_distance=0.35,
            previous=hp.dense_reference(0)[1],
        )
        slower = make_problem(
            a.q0, a.ref_pos, qd0=a.qd0, ref_vel=a.ref_vel, dt=0.08, min_distance=0.3
        )
        opened = make_problem(a.q0, a.ref_pos, qd0=a.qd0, v_max=OPEN, a_max=OPEN, min_distance=0.3)
        sequence = [a, b, b_next, slower, opened, b, a]
        cached = solver_of(backend)
        for problem in sequence:
            solution = cached.solve(problem)
            fresh = solver_of(backend).solve(problem)
            assert solution.success and fresh.success
            tol = max(backend.atol, 1e-6)
            np.testing.assert_allclose(solution.positions, fresh.positions, atol=tol)
            assert solution.objective == pytest.approx(fresh.objective, rel=backend.rtol, abs=1e-9)
            assert solution_quality(problem, solution)[1] <= backend.feas

    def test_failure_returns_fallback_and_solver_recovers(self, backend: Backend) -> None:
        """Infeasible and non-finite problems: the fallback trajectory, then a normal solve."""
        q0 = hp.APART[:2]
        ref = np.broadcast_to(q0, (5, 2, D)).copy()
        lower = np.array([-0.5, -0.5, 0.2, -1.0])
        infeasible = make_problem(
            q0, ref, qd0=np.full((2, D), 10.0), v_max=np.full(D, 0.5), a_max=np.full(D, 1.0),
            lower=lower,
        )  # fmt: skip
        nan_ref = ref.copy()
        nan_ref[2, 1, 0] = np.nan
        not_finite = make_problem(q0, nan_ref, lower=lower)
        feasible = make_problem(q0, ref, lower=lower)
        solver = solver_of(backend)
        assert solver.solve(feasible).success
        for problem in (infeasible, not_finite):
            solution = solver.solve(problem)
            assert not solution.success
            positions, velocities = fallback_trajectory(problem)
            np.testing.assert_array_equal(solution.positions, positions)
            np.testing.assert_array_equal(solution.velocities, velocities)
            recovered = solver.solve(feasible)
            assert recovered.success
            np.testing.assert_allclose(recovered.positions, ref, atol=backend.atol)

    def test_leaving_out_pairs_out_of_range_does_not_change_the_solution(
        self, backend: Backend
    ) -> None:
        """Only the pair that can meet: the same optimum, every pair of the full problem held."""
        q0, ref, v_max = hp.team_apart()
        h = ref.shape[0]
        common: dict[str, Any] = {"v_max": v_max, "a_max": np.full(D, 8.0), "min_distance": 0.2}
        full = make_problem(q0, ref, **common)
        near = make_problem(q0, ref, pairs=pairs_in_range(q0, v_max, DT, h, 0.2), **common)
        assert near.num_pairs == 1 < full.num_pairs == 6
        a, b = solver_of(backend).solve(full), solver_of(backend).solve(near)
        assert a.success and b.success
        # the same optimum; interior-point backends stop within their tolerance of it, and
        # the full problem's extra slacks move where they stop (by about 1e-5 m)
        np.testing.assert_allclose(b.positions, a.positions, atol=max(backend.atol, 1e-4))
        # separation is active between 0 and 1, and every pair of the full problem holds
        gap = np.linalg.norm(b.positions[:, 0, :3] - b.positions[:, 1, :3], axis=-1)
        assert gap.min() == pytest.approx(0.2, abs=1e-3)
        _, violation = solution_quality(full, b)
        assert violation <= backend.feas


def horizon_suite(
    *names: str | Backend,
    factory: Callable[[], HorizonSolver] | None = None,
    atol: float = 1e-5,
    rtol: float = 1e-6,
    feas: float = 1e-6,
    **params: Any,
) -> type:
    """The horizon suite as a pytest class, for registered backends or a factory.

    ``TestPiqp = horizon_suite("piqp")``; ``horizon_suite(factory=MySolver, atol=1e-4)``
    for a first-order backend held to looser tolerances.

    Args:
        *names: Registered names (``goc_framework.horizon_solvers``) or ready backends
            (which carry their own tolerances).
        factory: Builds the solver under test (a fresh one wherever a check needs one).
        atol: Tolerance on positions [m] of the named backends and the factory's.
        rtol: Their relative tolerance on objectives.
        feas: Their tolerance on a solution's constraint violation.
        **params: Constructor keywords of the one registered backend.

    Returns:
        A class to bind to a ``Test*`` name in a test module.
    """
    backends = resolve("horizon", names, factory, params)
    tuned = [b if b in names else replace(b, atol=atol, rtol=rtol, feas=feas) for b in backends]
    return suite_class("HorizonSuite", (HorizonChecks,), tuned)

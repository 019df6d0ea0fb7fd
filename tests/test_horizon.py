"""The short receding-horizon QP: builder (no solver) and every installed horizon backend."""

from __future__ import annotations

import itertools
from importlib.metadata import entry_points

import numpy as np
import pytest
import scipy.optimize
import scipy.sparse as sp

from goc_framework.errors import GocError, PluginError
from goc_framework.planning.problems.horizon import (
    FALLBACK_AXIS,
    HorizonProblem,
    HorizonProblemError,
    SparseQP,
    horizon_qp,
    horizon_qp_structure,
    horizon_qp_values,
    positions_velocities,
    separation_normals,
    stack_terms,
)
from goc_framework.planning.problems.horizon_terms import TERMS
from goc_framework.planning.slots import HorizonSolver
from goc_framework.testing.horizon_problems import DT, OPEN, D, kinematics, make_problem
from goc_framework.testing.horizon_problems import modelled_cost as direct_cost

NO_LOWER = -OPEN
NO_UPPER = OPEN


def pair_separations(problem: HorizonProblem, positions: np.ndarray) -> np.ndarray:
    """``(H, P)`` of ``n . (x_i[:3] - x_j[:3])``."""
    out = np.zeros((problem.horizon, problem.num_pairs))
    pairs = itertools.combinations(range(problem.num_agents), 2)
    for p, (i, j) in enumerate(pairs):
        for k in range(problem.horizon):
            out[k, p] = problem.normals[k, p] @ (positions[k, i, :3] - positions[k, j, :3])
    return out


def constant_velocity_reference(q0: np.ndarray, velocity: np.ndarray, horizon: int) -> np.ndarray:
    steps = np.arange(1, horizon + 1)[:, None, None]
    return q0[None] + steps * DT * velocity[None]


TWO_APART = np.array([[0.0, 0.0, 0.3, 0.0], [0.6, 0.2, 0.3, 0.1]])


# ----------------------------------------------------------------------------- builder


@pytest.mark.parametrize("num_agents", [1, 2, 3])
def test_dimensions_and_structure(num_agents: int) -> None:
    h = 5
    rng = np.random.default_rng(num_agents)
    q0 = rng.normal(size=(num_agents, D))
    problem = make_problem(q0, rng.normal(size=(h, num_agents, D)))
    every = tuple(itertools.combinations(range(num_agents), 2))
    assert problem.structure_key == (h, num_agents, D, every)
    pairs = num_agents * (num_agents - 1) // 2
    assert problem.num_pairs == pairs
    assert problem.normals.shape == (h, pairs, 3)
    qp = horizon_qp(problem)
    n_x, n_s = h * num_agents * D, h * pairs
    assert qp.P.shape == (n_x + n_s, n_x + n_s)
    assert qp.C.shape == (3 * n_x + 2 * n_s, n_x + n_s)
    assert qp.q.shape == (n_x + n_s,)
    assert qp.l.shape == qp.u.shape == (3 * n_x + 2 * n_s,)
    assert isinstance(qp.P, sp.csc_matrix) and isinstance(qp.C, sp.csc_matrix)
    assert (sp.triu(qp.P) != qp.P).nnz == 0  # upper triangle only
    full = qp.P.toarray() + np.triu(qp.P.toarray(), 1).T
    assert np.linalg.eigvalsh(full).min() > 0.0  # strictly convex


def test_cost_equals_direct_cost() -> None:
    rng = np.random.default_rng(0)
    q0 = rng.normal(size=(3, D))
    problem = make_problem(
        q0,
        rng.normal(size=(4, 3, D)),
        qd0=rng.normal(size=(3, D)),
        ref_vel=rng.normal(size=(4, 3, D)),
    )
    qp = horizon_qp(problem)
    for _ in range(3):
        w = rng.normal(size=qp.q.size)
        n_x = 4 * 3 * D
        expected = direct_cost(problem, w[:n_x].reshape(4, 3, D), w[n_x:])
        assert qp.objective(w) == pytest.approx(expected, rel=1e-10)


def test_rows_give_velocities_accelerations_bounds_and_separation() -> None:
    rng = np.random.default_rng(1)
    h, m = 4, 2
    q0 = rng.normal(size=(m, D))
    qd0 = rng.normal(size=(m, D))
    ref = constant_velocity_reference(q0, rng.normal(size=(m, D)), h) + 0.01 * rng.normal(
        size=(h, m, D)
    )
    v_max, a_max = np.array([1.0, 2.0, 3.0, 4.0]), np.array([5.0, 6.0, 7.0, 8.0])
    lower, upper = np.array([-1.0, -2.0, 0.05, -np.inf]), np.array([1.0, 2.0, np.inf, np.pi])
    problem = make_problem(
        q0, ref, qd0=qd0, v_max=v_max, a_max=a_max, lower=lower, upper=upper, min_distance=0.2
    )
    structure = horizon_qp_structure(problem.structure_key)
    qp = horizon_qp(problem)
    slack = rng.uniform(size=h)
    w = np.concatenate([ref.ravel(), slack])
    cw = qp.C @ w
    v, a = kinematics(problem, ref)
    # The constant parts that x_0 = q0 and v_0 = qd0 contribute.
    v_off = np.zeros((h, m, D))
    v_off[0] = -q0 / DT
    a_off = np.zeros((h, m, D))
    a_off[0] = -q0 / DT**2 - qd0 / DT
    a_off[1] = q0 / DT**2
    vel, acc, box, sep_rows, slack_rows = (
        structure.term_rows(name)
        for name in ("velocity", "acceleration", "box", "separation", "slack")
    )
    np.testing.assert_allclose(cw[vel], (v - v_off).ravel(), atol=1e-9)
    np.testing.assert_allclose(cw[acc], (a - a_off).ravel(), atol=1e-7)
    tile = (h, m, 1)
    np.testing.assert_allclose(qp.l[vel], (-np.tile(v_max, tile) - v_off).ravel())
    np.testing.assert_allclose(qp.u[vel], (np.tile(v_max, tile) - v_off).ravel())
    np.testing.assert_allclose(qp.u[acc], (np.tile(a_max, tile) - a_off).ravel())
    np.testing.assert_allclose(cw[box], ref.ravel())
    np.testing.assert_array_equal(qp.l[box], np.tile(lower, tile).ravel())
    np.testing.assert_array_equal(qp.u[box], np.tile(upper, tile).ravel())
    sep = pair_separations(problem, ref)[:, 0]
    np.testing.assert_allclose(cw[sep_rows], sep + slack)
    np.testing.assert_array_equal(qp.l[sep_rows], 0.2)
    np.testing.assert_allclose(cw[slack_rows], slack)
    assert np.all(qp.l[slack_rows] == 0.0)
    assert np.all(np.isinf(qp.u[sep_rows]) & np.isinf(qp.u[slack_rows]))


def test_pattern_depends_only_on_structure_key() -> None:
    rng = np.random.default_rng(2)
    problems = [
        make_problem(rng.normal(size=(2, D)), rng.normal(size=(6, 2, D)), dt=dt, w_vel=w_vel)
        for dt, w_vel in [(0.05, 0.01), (0.1, 0.0)]
    ]
    a, b = (horizon_qp(p) for p in problems)
    for left, right in [(a.P, b.P), (a.C, b.C)]:
        np.testing.assert_array_equal(left.indptr, right.indptr)
        np.testing.assert_array_equal(left.indices, right.indices)
    values = horizon_qp_values(problems[1])
    assert values.c_data.shape == a.C.data.shape and values.p_data.shape == a.P.data.shape


def test_single_agent_has_no_separation() -> None:
    problem = make_problem(np.zeros((1, D)), np.ones((3, 1, D)))
    assert problem.structure_key == (3, 1, D, ())
    qp = horizon_qp(problem)
    assert qp.C.shape == (3 * 3 * D, 3 * D)


def three_agent_problem(rng: np.random.Generator) -> HorizonProblem:
    return make_problem(
        rng.normal(size=(3, D)),
        rng.normal(size=(4, 3, D)),
        qd0=rng.normal(size=(3, D)),
        v_max=np.array([1.0, 2.0, np.inf, 4.0]),
        lower=np.array([-1.0, -np.inf, 0.0, -np.inf]),
        previous=rng.normal(size=(4, 3, D)),
    )


def test_terms_own_consecutive_rows_and_the_bound_rows() -> None:
    problem = three_agent_problem(np.random.default_rng(3))
    structure = horizon_qp_structure(problem.structure_key)
    names = [term.name for term in TERMS]
    assert names == ["position", "velocity", "acceleration", "box", "separation", "slack"]
    rows = [structure.term_rows(name) for name in names]
    assert rows[0] == slice(0, 0)  # the tracking cost has no rows
    assert [r.start for r in rows[1:]] == [r.stop for r in rows[:-1]]
    assert rows[-1].stop == structure.num_rows
    box, slack = structure.term_rows("box"), structure.term_rows("slack")
    expected = np.concatenate([np.arange(box.start, box.stop), np.arange(slack.start, slack.stop)])
    np.testing.assert_array_equal(structure.bound_rows, expected)
    np.testing.assert_array_equal(structure.bound_cols, np.arange(structure.num_vars))
    c = horizon_qp(problem).C.toarray()
    np.testing.assert_array_equal(c[structure.bound_rows], np.eye(structure.num_vars))
    with pytest.raises(KeyError, match="no horizon term 'jerk'"):
        structure.term_rows("jerk")


def test_each_term_gives_values_that_fit_its_pattern() -> None:
    problem = three_agent_problem(np.random.default_rng(4))
    structure = horizon_qp_structure(problem.structure_key)
    for stacked in structure.terms:
        pattern = stacked.pattern
        values = stacked.term.values(problem, pattern)
        assert values.coefficients.shape == pattern.rows.shape == pattern.cols.shape
        assert values.lower.shape == values.upper.shape == (pattern.num_rows,)
        assert (values.cost is None) == (pattern.cost is None) == (stacked.cost is None)
        if pattern.cost is not None and values.cost is not None:
            variables = pattern.cost.variables
            assert values.cost.q.shape == (variables.stop - variables.start,)


def test_a_subset_of_the_terms_stacks_to_their_rows_and_costs() -> None:
    problem = three_agent_problem(np.random.default_rng(5))
    velocity, box = TERMS[1], TERMS[3]
    sub = stack_terms(problem.structure_key, (box, velocity))
    full = horizon_qp_structure(problem.structure_key)
    values, full_qp = horizon_qp_values(problem, sub), horizon_qp(problem)
    rows = np.r_[full.term_rows("box"), full.term_rows("velocity")]
    np.testing.assert_array_equal(sub.c_matrix(values.c_data).toarray(), full_qp.C[rows].toarray())
    np.testing.assert_array_equal(values.l, full_qp.l[rows])
    np.testing.assert_array_equal(values.u, full_qp.u[rows])
    # Only the velocity cost: w_vel |D1 x / dt + v_off - ref_vel|^2.
    w = np.random.default_rng(6).normal(size=sub.num_vars)
    v, _ = kinematics(problem, w[: problem.ref_pos.size].reshape(problem.ref_pos.shape))
    sub_qp = SparseQP(
        sub.p_matrix(values.p_data),
        values.q,
        sub.c_matrix(values.c_data),
        values.l,
        values.u,
        values.offset,
    )
    expected = problem.w_vel * float(np.sum((v - problem.ref_vel) ** 2))
    assert sub_qp.objective(w) == pytest.approx(expected, rel=1e-10)


def test_normals_from_reference_previous_and_fallbacks() -> None:
    q0 = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    ref = np.zeros((3, 3, D))
    ref[:, 0, 0] = 2.0  # agent 0 at x = 2, agents 1 and 2 at the origin in the reference
    problem = make_problem(q0, ref)
    np.testing.assert_allclose(problem.normals[:, 0], np.broadcast_to([1.0, 0.0, 0.0], (3, 3)))
    np.testing.assert_allclose(np.linalg.norm(problem.normals, axis=-1), 1.0)
    # Pair (1, 2) coincides in the reference and at q0: the fixed axis.
    np.testing.assert_allclose(problem.normals[:, 2], np.broadcast_to(FALLBACK_AXIS, (3, 3)))
    # Pair (0, 1): coincident prediction falls back to q0_0 - q0_1 = (0, -1, 0).
    normals = separation_normals(q0, np.zeros((2, 3, D)))
    np.testing.assert_allclose(normals[:, 0], np.broadcast_to([0.0, -1.0, 0.0], (2, 3)))
    # previous is shifted by one step: step k uses previous[k + 1], the last step repeats.
    previous = np.zeros((3, 3, D))
    previous[0, 0, 2] = 1.0  # +z at the old first step (dropped by the shift)
    previous[1:, 0, 1] = [1.0, -1.0]
    shifted = make_problem(q0, ref, previous=previous)
    np.testing.assert_allclose(shifted.normals[:, 0], [[0, 1, 0], [0, -1, 0], [0, -1, 0]])


def test_invalid_inputs_raise_goc_errors() -> None:
    with pytest.raises(HorizonProblemError, match="valid"):
        make_problem(np.zeros((1, D)), np.ones((3, 1, D)), w_typo=1.0)
    with pytest.raises(GocError):
        make_problem(np.zeros((2, D)), np.ones((3, 1, D)))
    with pytest.raises(GocError):
        make_problem(np.zeros((1, D)), np.ones((3, 1, D)), dt=0.0)


def test_positions_velocities_roundtrip() -> None:
    rng = np.random.default_rng(3)
    q0 = rng.normal(size=(2, D))
    ref = rng.normal(size=(5, 2, D))
    problem = make_problem(q0, ref)
    w = np.concatenate([ref.ravel(), np.zeros(5)])
    positions, velocities = positions_velocities(problem, w)
    np.testing.assert_array_equal(positions, ref)
    np.testing.assert_allclose(velocities, kinematics(problem, ref)[0])


# ----------------------------------------------------------------------------- backends


def _backend_params() -> list:
    params = []
    for ep in sorted(entry_points(group="goc_framework.horizon_solvers"), key=lambda e: e.name):
        params.append(pytest.param(ep, id=ep.name))
    return params


@pytest.fixture(params=_backend_params())
def make_solver(request: pytest.FixtureRequest):
    ep = request.param

    def factory() -> HorizonSolver:
        try:
            return ep.load()()
        except (ImportError, PluginError) as error:
            pytest.skip(f"horizon backend {ep.name} unavailable: {error}")

    return factory


def test_backends_are_registered() -> None:
    names = {ep.name for ep in entry_points(group="goc_framework.horizon_solvers")}
    assert "piqp" in names


@pytest.mark.parametrize("num_agents", [1, 2])
def test_consistent_reference_is_the_solution(make_solver, num_agents: int) -> None:
    q0 = TWO_APART[:num_agents]
    velocity = np.array([[0.1, -0.05, 0.02, 0.3], [-0.1, 0.05, 0.0, -0.2]])[:num_agents]
    ref = constant_velocity_reference(q0, velocity, 8)
    problem = make_problem(
        q0,
        ref,
        qd0=velocity,
        ref_vel=np.broadcast_to(velocity, ref.shape),
        v_max=np.full(D, 1.0),
        a_max=np.full(D, 2.0),
        lower=np.array([-1.0, -1.0, 0.1, -np.pi]),
        upper=np.array([1.0, 1.0, 1.0, np.pi]),
        min_distance=0.2,
    )
    solution = make_solver().solve(problem)
    assert solution.success
    assert solution.positions.shape == solution.velocities.shape == ref.shape
    np.testing.assert_allclose(solution.positions, ref, atol=1e-4)
    np.testing.assert_allclose(solution.velocities, problem.ref_vel, atol=1e-3)
    assert solution.objective == pytest.approx(0.0, abs=1e-5)
    assert {"iterations", "status", "solve_time_s"} <= set(solution.info)


def test_far_jump_respects_limits_and_bounds(make_solver) -> None:
    q0 = TWO_APART
    ref = np.broadcast_to(q0 + np.array([3.0, -2.0, -5.0, 2.0]), (10, 2, D)).copy()
    v_max, a_max = np.array([0.5, 0.4, 0.3, 1.0]), np.array([2.0, 1.5, 1.0, 4.0])
    lower, upper = np.array([-np.inf, -1.0, 0.1, -np.pi / 2]), np.array([2.0, 1.0, 1.0, np.pi / 2])
    qd0 = np.array([[0.4, 0.0, -0.2, 0.5], [0.0, -0.3, 0.0, -0.8]])
    problem = make_problem(
        q0, ref, qd0=qd0, v_max=v_max, a_max=a_max, lower=lower, upper=upper, min_distance=0.2
    )
    solution = make_solver().solve(problem)
    assert solution.success
    v, a = kinematics(problem, solution.positions)
    np.testing.assert_allclose(solution.velocities, v, atol=1e-9)
    assert np.all(np.abs(v) <= v_max + 1e-6)
    assert np.all(np.abs(a) <= a_max + 1e-6)
    assert np.all(solution.positions >= lower - 1e-6)
    assert np.all(solution.positions <= upper + 1e-6)
    # the limits are active, not trivially met: every axis reaches its a_max (measured)
    np.testing.assert_allclose(np.abs(a).max(axis=(0, 1)), a_max, rtol=1e-6)


def test_crossing_agents_keep_their_distance(make_solver) -> None:
    h, d_min = 12, 0.2
    q0 = np.array([[-0.3, 0.0, 0.3, 0.0], [0.3, 0.05, 0.3, 0.0]])
    goal = q0[::-1].copy()
    frac = np.linspace(0.0, 1.0, h + 1)[1:, None, None]
    ref = (1.0 - frac) * q0[None] + frac * goal[None]  # the references pass within 0.05 m
    solver = make_solver()
    previous = None
    for _ in range(2):
        problem = make_problem(
            q0,
            ref,
            v_max=np.full(D, 10.0),  # loose enough for the normals' turn at the crossing
            a_max=np.full(D, 1e3),
            min_distance=d_min,
            previous=previous,
        )
        solution = solver.solve(problem)
        assert solution.success
        assert np.all(pair_separations(problem, solution.positions) >= d_min - 1e-6)
        distance = np.linalg.norm(
            solution.positions[:, 0, :3] - solution.positions[:, 1, :3], axis=-1
        )
        assert np.all(distance >= d_min - 1e-6)
        previous = solution.positions


def test_start_too_close_is_solved_with_slack(make_solver) -> None:
    d_min = 0.3
    q0 = np.array([[0.0, 0.0, 0.3, 0.0], [0.05, 0.0, 0.3, 0.0]])
    ref = np.broadcast_to(q0, (6, 2, D)).copy()
    v_max, a_max = np.full(D, 0.5), np.full(D, 5.0)
    problem = make_problem(q0, ref, v_max=v_max, a_max=a_max, min_distance=d_min)
    solution = make_solver().solve(problem)
    assert solution.success
    v, a = kinematics(problem, solution.positions)
    assert np.all(np.abs(v) <= v_max + 1e-6) and np.all(np.abs(a) <= a_max + 1e-6)
    separation = pair_separations(problem, solution.positions)[:, 0]
    assert separation[0] < d_min  # cannot be met at the first step: the slack takes it
    assert np.all(np.diff(separation) >= -1e-6)  # the agents move apart
    assert separation[-1] > separation[0] + 0.1


def _independent_least_squares(problem: HorizonProblem) -> np.ndarray:
    """The unconstrained optimum, from a dense residual system written out row by row."""
    h, m, d = problem.horizon, problem.num_agents, problem.dof
    n_x = h * m * d

    def index(k: int, j: int, c: int) -> int:
        return (k * m + j) * d + c

    rows, rhs = [], []
    for k, j, c in itertools.product(range(h), range(m), range(d)):
        sq = np.sqrt
        row = np.zeros(n_x)
        row[index(k, j, c)] = sq(problem.w_pos)
        rows.append(row)
        rhs.append(sq(problem.w_pos) * problem.ref_pos[k, j, c])
        row = np.zeros(n_x)  # sqrt(w_vel) (x_k - x_{k-1}) / dt = sqrt(w_vel) ref_vel
        row[index(k, j, c)] = sq(problem.w_vel) / problem.dt
        target = problem.ref_vel[k, j, c]
        if k == 0:
            target += problem.q0[j, c] / problem.dt
        else:
            row[index(k - 1, j, c)] = -sq(problem.w_vel) / problem.dt
        rows.append(row)
        rhs.append(sq(problem.w_vel) * target)
        row = np.zeros(n_x)  # sqrt(w_acc) (x_k - 2 x_{k-1} + x_{k-2}) / dt^2 with x_0, v_0
        scale = sq(problem.w_acc) / problem.dt**2
        row[index(k, j, c)] = scale
        target = 0.0
        if k == 0:
            target = problem.q0[j, c] / problem.dt**2 + problem.qd0[j, c] / problem.dt
        elif k == 1:
            row[index(0, j, c)] = -2.0 * scale
            target = -problem.q0[j, c] / problem.dt**2
        else:
            row[index(k - 1, j, c)] = -2.0 * scale
            row[index(k - 2, j, c)] = scale
        rows.append(row)
        rhs.append(sq(problem.w_acc) * target)
    solution, *_ = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)
    return solution.reshape(h, m, d)


def test_matches_independent_unconstrained_optimum(make_solver) -> None:
    rng = np.random.default_rng(4)
    q0 = TWO_APART
    ref = q0[None] + 0.02 * rng.normal(size=(4, 2, D))
    problem = make_problem(
        q0, ref, qd0=0.1 * rng.normal(size=(2, D)), ref_vel=0.1 * rng.normal(size=(4, 2, D))
    )
    expected = _independent_least_squares(problem)
    solution = make_solver().solve(problem)
    assert solution.success
    np.testing.assert_allclose(solution.positions, expected, atol=1e-5)
    assert solution.objective == pytest.approx(
        direct_cost(problem, expected, np.zeros(4)), rel=1e-5, abs=1e-8
    )


def test_matches_independent_constrained_optimum(make_solver) -> None:
    h, m, d_min = 3, 2, 0.25
    # Agent 1 stays on the +x side of agent 0 (normals -x) and they approach: the references
    # are closer than d_min, the y references further than v_max allows and the z
    # references below the bound, so separation, velocity and bound constraints are active.
    q0 = np.array([[0.0, 0.0, 0.3, 0.0], [0.3, 0.0, 0.3, 0.0]])
    ref = np.broadcast_to(np.array([[0.15, 0.5, 0.1, 0.5], [0.25, 0.5, 0.1, -0.5]]), (h, m, D))
    v_max, a_max = np.array([0.5, 0.3, 1.0, 2.0]), np.array([20.0, 20.0, 10.0, 40.0])
    lower, upper = np.array([-1.0, -1.0, 0.28, -1.0]), np.array([1.0, 1.0, 1.0, 1.0])
    qd0 = np.array([[0.3, 0.1, -0.1, 0.2], [-0.3, 0.0, 0.05, -0.1]])  # approaching in x
    problem = make_problem(
        q0, ref, qd0=qd0, v_max=v_max, a_max=a_max, lower=lower, upper=upper, min_distance=d_min
    )
    no_slack = np.zeros(h)

    def cost(w: np.ndarray) -> float:
        return direct_cost(problem, w.reshape(h, m, D), no_slack)

    def gradient(w: np.ndarray) -> np.ndarray:
        # Central differences are exact (up to rounding) for a quadratic.
        step = 1e-3 * np.eye(w.size)
        return np.array([(cost(w + e) - cost(w - e)) / 2e-3 for e in step])

    def inequalities(w: np.ndarray) -> np.ndarray:
        x = w.reshape(h, m, D)
        v, a = kinematics(problem, x)
        sep = pair_separations(problem, x)[:, 0] - d_min
        return np.concatenate(
            [
                (v_max - v).ravel(),
                (v_max + v).ravel(),
                (a_max - a).ravel(),
                (a_max + a).ravel(),
                (x - lower).ravel(),
                (upper - x).ravel(),
                sep,
            ]
        )

    # The instance is feasible without slack, so the slack-free problem has the same optimum.
    reference = scipy.optimize.minimize(
        cost,
        np.broadcast_to(q0, (h, m, D)).ravel(),
        jac=gradient,
        method="SLSQP",
        constraints=[{"type": "ineq", "fun": inequalities}],
        options={"ftol": 1e-12, "maxiter": 1000},
    )
    assert reference.success, reference.message
    solution = make_solver().solve(problem)
    assert solution.success
    x_ref = reference.x.reshape(h, m, D)
    assert np.max(np.abs(kinematics(problem, x_ref)[0]) - v_max) > -1e-6  # a limit is active
    assert np.min(pair_separations(problem, x_ref)) < d_min + 1e-6  # so is the separation
    assert np.min(x_ref[..., 2]) < lower[2] + 1e-6  # and a bound
    np.testing.assert_allclose(solution.positions, x_ref, atol=1e-5)
    assert solution.objective == pytest.approx(reference.fun, rel=1e-5)


def test_cached_update_equals_fresh_solve(make_solver) -> None:
    rng = np.random.default_rng(6)
    h = 10

    def random_problem(dt: float) -> HorizonProblem:
        q0 = TWO_APART + 0.02 * rng.normal(size=(2, D))
        return make_problem(
            q0,
            q0[None] + np.cumsum(0.02 * rng.normal(size=(h, 2, D)), axis=0),
            qd0=0.1 * rng.normal(size=(2, D)),
            v_max=np.full(D, 0.3),
            a_max=np.full(D, 3.0),
            lower=np.array([-1.0, -1.0, 0.25, -np.inf]),
            upper=np.full(D, np.inf),
            min_distance=0.3,
            dt=dt,
        )

    problem_a, problem_b = random_problem(0.05), random_problem(0.1)  # P changes too
    qp_a, qp_b = horizon_qp(problem_a), horizon_qp(problem_b)
    np.testing.assert_array_equal(qp_a.C.indptr, qp_b.C.indptr)
    np.testing.assert_array_equal(qp_a.C.indices, qp_b.C.indices)
    cached = make_solver()
    first = cached.solve(problem_a)
    second = cached.solve(problem_b)
    fresh = make_solver().solve(problem_b)
    assert first.success and second.success and fresh.success
    np.testing.assert_allclose(second.positions, fresh.positions, atol=1e-6)
    assert second.objective == pytest.approx(fresh.objective, rel=1e-7)
    # And back to A, through a change of structure in between.
    other = make_problem(np.vstack([TWO_APART, [[1.0, 1.0, 0.3, 0.0]]]), np.zeros((h, 3, D)))
    assert cached.solve(other).success
    again = cached.solve(problem_a)
    np.testing.assert_allclose(again.positions, first.positions, atol=1e-6)


def test_infeasible_problem_fails_without_raising(make_solver) -> None:
    q0 = TWO_APART
    qd0 = np.full((2, D), 10.0)  # far beyond what v_max and a_max allow to stop in one step
    ref = np.broadcast_to(q0, (5, 2, D)).copy()
    lower = np.array([-0.5, -0.5, 0.2, -1.0])
    problem = make_problem(
        q0, ref, qd0=qd0, v_max=np.full(D, 0.5), a_max=np.full(D, 1.0), lower=lower
    )
    solver = make_solver()
    solution = solver.solve(problem)
    assert not solution.success
    assert solution.positions.shape == (5, 2, D) and np.all(np.isfinite(solution.positions))
    assert np.all(solution.positions >= lower)
    # The solver stays usable afterwards.
    ok = make_problem(q0, ref)
    assert solver.solve(ok).success


@pytest.mark.parametrize("num_agents", [1, 2])
def test_open_limits_equal_huge_limits(make_solver, num_agents: int) -> None:
    q0 = TWO_APART[:num_agents]
    ref = q0[None] + np.linspace(0.0, 1.0, 8)[:, None, None] * np.array([0.5, 0.2, -0.1, 0.3])
    solver = make_solver()
    open_limits = make_problem(q0, ref, v_max=NO_UPPER, a_max=NO_UPPER)
    huge_limits = make_problem(q0, ref, v_max=np.full(D, 1e4), a_max=np.full(D, 1e4))
    first, second = solver.solve(open_limits), solver.solve(huge_limits)
    assert first.success and second.success
    np.testing.assert_allclose(first.positions, second.positions, atol=1e-5)
    assert solver.solve(open_limits).success  # and back (a change of open rows)

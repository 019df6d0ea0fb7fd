"""Conformance suite of the horizon slot: every installed backend on problems with known answers.

Every backend registered under ``goc_framework.horizon_solvers`` is run (a backend whose
optional dependency is missing is skipped with its ``pip install`` hint), plus the cvxpy
backend with other cvxpy solvers. The known answers come from the problem's own math, never
from the builder's matrices: a consistent reference (the answer is the reference), closed
forms for an active velocity limit and for separation with and without slack, a bounded
least-squares solve in velocity increments (scipy BVLS), and an independent dense QP (an
exact primal active-set method from an LP start, its KKT conditions asserted). Feasibility
and optimality of every solution are measured with :func:`solution_quality` from the
problem alone.
"""

from __future__ import annotations

import itertools
import sys
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from importlib.metadata import EntryPoint, entry_points

import numpy as np
import pytest
import scipy.optimize

from goc_framework.errors import ConfigError, PluginError
from goc_framework.planning.problems.horizon import (
    HorizonLimits,
    HorizonProblem,
    HorizonProblemError,
    build_horizon_problem,
    fallback_trajectory,
    pairs_in_range,
    solution_quality,
)
from goc_framework.planning.slots import HorizonSolution, HorizonSolver

GROUP = "goc_framework.horizon_solvers"
D = 4
DT = 0.05
OPEN = np.full(D, np.inf)
LOOSE = np.full(D, 1e3)


# ----------------------------------------------------------------------------- backends


@dataclass(frozen=True)
class Backend:
    """A horizon solver factory and the accuracy it is held to.

    Attributes:
        name: Test id.
        make: Builds a fresh solver (skips the test when the backend is unavailable).
        atol: Tolerance on positions [m] against a known answer.
        rtol: Relative tolerance on objectives.
        feas: Tolerance on the violation of :func:`solution_quality`.
    """

    name: str
    make: Callable[[], HorizonSolver]
    atol: float = 1e-5
    rtol: float = 1e-6
    feas: float = 1e-6


def _load(ep: EntryPoint, **params: object) -> HorizonSolver:
    """Instantiate an entry point's backend; skip (with its message) when it needs an install."""
    try:
        return ep.load()(**params)
    except PluginError as error:
        if "pip install" in str(error):
            pytest.skip(str(error))
        raise


def _registered() -> dict[str, EntryPoint]:
    return {ep.name: ep for ep in entry_points(group=GROUP)}


def _cvxpy_with(solver: str, **options: object) -> Callable[[], HorizonSolver]:
    def make() -> HorizonSolver:
        ep = _registered().get("cvxpy")
        if ep is None:
            pytest.skip("no 'cvxpy' horizon backend is registered")
        try:
            return _load(ep, solver=solver, solver_options=options or None)
        except ConfigError as error:
            pytest.skip(f"cvxpy solver {solver} is not installed: {error}")

    return make


# OSQP is a first-order method: ask for tight residuals and solution polishing, and still
# hold it to looser tolerances than the interior-point backends. On these QPs OSQP's Ruiz
# scaling stalls it (user_limit, or 1e-5..1e-1 m off after polishing); unscaled with
# rho = 1 it converges in ~2e4 iterations and the polished solution is exact.
OSQP_OPTIONS = {
    "eps_abs": 1e-7,
    "eps_rel": 1e-7,
    "max_iter": 100_000,
    "polishing": True,
    "scaling": 0,
    "rho": 1.0,
}


def _backends() -> list[Backend]:
    backends = [
        Backend(name, lambda ep=ep: _load(ep)) for name, ep in sorted(_registered().items())
    ]
    backends.append(Backend("cvxpy-PIQP", _cvxpy_with("PIQP")))
    backends.append(
        Backend("cvxpy-OSQP", _cvxpy_with("OSQP", **OSQP_OPTIONS), atol=1e-4, rtol=1e-4, feas=1e-5)
    )
    return backends


BACKENDS = _backends()


@pytest.fixture(params=[pytest.param(b, id=b.name) for b in BACKENDS])
def backend(request: pytest.FixtureRequest) -> Backend:
    return request.param


def test_backend_is_a_horizon_solver_named_like_its_entry_point(backend: Backend) -> None:
    assert "piqp" in _registered()
    solver = backend.make()
    assert isinstance(solver, HorizonSolver)
    assert solver.name == backend.name.split("-")[0]


# ----------------------------------------------------------------------------- helpers


def make_problem(
    q0: np.ndarray,
    ref_pos: np.ndarray,
    *,
    qd0: np.ndarray | None = None,
    ref_vel: np.ndarray | None = None,
    v_max: np.ndarray = LOOSE,
    a_max: np.ndarray = LOOSE,
    lower: np.ndarray = -OPEN,
    upper: np.ndarray = OPEN,
    min_distance: float = 0.1,
    previous: np.ndarray | None = None,
    dt: float = DT,
    **weights: float,
) -> HorizonProblem:
    q0 = np.asarray(q0, dtype=float)
    ref_pos = np.asarray(ref_pos, dtype=float)
    return build_horizon_problem(
        q0=q0,
        qd0=np.zeros_like(q0) if qd0 is None else qd0,
        ref_pos=ref_pos,
        ref_vel=np.zeros_like(ref_pos) if ref_vel is None else ref_vel,
        dt=dt,
        limits=HorizonLimits(v_max, a_max, lower, upper, min_distance),
        previous=previous,
        **weights,
    )


def kinematics(problem: HorizonProblem, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Velocities and accelerations of ``x`` by finite differences from ``q0``, ``qd0``."""
    v = np.diff(np.concatenate([problem.q0[None], x]), axis=0) / problem.dt
    a = np.diff(np.concatenate([problem.qd0[None], v]), axis=0) / problem.dt
    return v, a


def separations(problem: HorizonProblem, x: np.ndarray) -> np.ndarray:
    """``(H, P)`` of ``n_{k,p} . (x_k[i] - x_k[j])[:3]``."""
    out = np.zeros((problem.horizon, problem.num_pairs))
    for p, (i, j) in enumerate(itertools.combinations(range(problem.num_agents), 2)):
        out[:, p] = np.sum(problem.normals[:, p] * (x[:, i, :3] - x[:, j, :3]), axis=-1)
    return out


def modelled_cost(problem: HorizonProblem, x: np.ndarray, slack: np.ndarray) -> float:
    """The cost of the module docstring, written out directly."""
    v, a = kinematics(problem, x)
    return float(
        problem.w_pos * np.sum((x - problem.ref_pos) ** 2)
        + problem.w_vel * np.sum((v - problem.ref_vel) ** 2)
        + problem.w_acc * np.sum(a**2)
        + problem.w_slack * np.sum(slack)
        + 0.5 * problem.w_slack_quad * np.sum(slack**2)
    )


def hard_violation(problem: HorizonProblem, x: np.ndarray) -> float:
    """Max violation of the velocity, acceleration and box constraints, written out directly."""
    v, a = kinematics(problem, x)
    excess = [
        np.abs(v) - problem.v_max,
        np.abs(a) - problem.a_max,
        problem.lower - x,
        x - problem.upper,
    ]
    return max(0.0, *(float(np.max(e)) for e in excess))


def check_solution(
    backend: Backend,
    problem: HorizonProblem,
    solution: HorizonSolution,
    expected: np.ndarray,
    expected_objective: float,
) -> None:
    """Success, the known positions and objective, consistent velocities, and feasibility."""
    assert solution.success, solution.info
    assert solution.positions.shape == solution.velocities.shape == problem.ref_pos.shape
    np.testing.assert_allclose(solution.positions, expected, atol=backend.atol, rtol=0.0)
    np.testing.assert_allclose(
        solution.velocities, kinematics(problem, solution.positions)[0], atol=1e-9
    )
    scale = max(1.0, abs(expected_objective))
    assert abs(solution.objective - expected_objective) <= backend.rtol * scale
    objective, violation = solution_quality(problem, solution)
    assert violation <= backend.feas
    assert hard_violation(problem, solution.positions) <= backend.feas
    assert abs(objective - expected_objective) <= backend.rtol * scale
    assert {"iterations", "status", "solve_time_s"} <= set(solution.info)


APART = np.array(
    [[0.0, 0.0, 0.3, 0.0], [0.6, 0.2, 0.3, 0.1], [-0.4, 0.5, 0.4, -0.2]]
)  # pairwise >= 0.6 m apart


# ----------------------------------------------------------------------------- known answers


@pytest.mark.parametrize("num_agents", [1, 2, 3])
def test_consistent_reference_is_tracked_exactly(backend: Backend, num_agents: int) -> None:
    h = 8
    q0 = APART[:num_agents]
    velocity = np.array([[0.1, -0.05, 0.02, 0.3], [-0.1, 0.05, 0.0, -0.2], [0.05, 0.1, 0.0, 0.1]])
    velocity = velocity[:num_agents]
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
    solution = backend.make().solve(problem)
    check_solution(backend, problem, solution, ref, 0.0)
    np.testing.assert_allclose(solution.velocities, problem.ref_vel, atol=2 * backend.atol / DT)


def test_active_velocity_limit_closed_form(backend: Backend) -> None:
    # Only tracking is weighted and accelerations are free, so the optimum moves each
    # coordinate towards its far target at the limit: x_k = q0 + clip(R - q0, -k v dt, k v dt)
    # minimises every term of the cost separately and is feasible. The targets are reached
    # within a step (not at its end), so no limit is weakly active (degenerate).
    h = 10
    q0 = np.array([[0.1, -0.2, 0.3, 0.0]])
    target = np.array([0.43, -0.2, 0.3, -0.55])  # x reached at k = 7, theta at k = 6
    v_max = np.array([1.0, 1.0, 1.0, 2.0])
    problem = make_problem(
        q0,
        np.broadcast_to(target, (h, 1, D)),
        v_max=v_max,
        a_max=OPEN,
        w_vel=0.0,
        w_acc=0.0,
    )
    reach = np.arange(1, h + 1)[:, None] * v_max * DT  # (H, d)
    expected = (q0 + np.clip(target - q0, -reach, reach))[:, None, :]
    assert np.sum(np.abs(kinematics(problem, expected)[0]) >= v_max - 1e-12) == 6 + 5
    expected_objective = float(np.sum((expected - target) ** 2))
    assert expected_objective == pytest.approx(
        sum((0.33 - 0.05 * k) ** 2 for k in range(1, 7))
        + sum((0.55 - 0.1 * k) ** 2 for k in range(1, 6))
    )
    solution = backend.make().solve(problem)
    check_solution(backend, problem, solution, expected, expected_objective)


def _velocity_increment_lsq(problem: HorizonProblem, coordinate: int) -> np.ndarray:
    """One agent, one coordinate, no acceleration limit: bounded least squares in ``u``.

    With ``u_k = x_k - x_{k-1}`` the velocity limits are the bounds ``|u_k| <= v_max dt``
    and the cost is ``|A u - b|^2``; ``scipy.optimize.lsq_linear`` (BVLS, an exact active-set
    method) solves it. Returns ``x_k``, ``k = 1..H``.
    """
    h, dt = problem.horizon, problem.dt
    x0, v0 = problem.q0[0, coordinate], problem.qd0[0, coordinate]
    ref = problem.ref_pos[:, 0, coordinate]
    ref_v = problem.ref_vel[:, 0, coordinate]
    cumulative = np.tril(np.ones((h, h)))  # x = x0 + L u
    difference = np.eye(h) - np.eye(h, k=-1)  # u_k - u_{k-1}, u_0 = v0 dt
    first = np.zeros(h)
    first[0] = v0 * dt
    sw_p, sw_v, sw_a = np.sqrt([problem.w_pos, problem.w_vel, problem.w_acc])
    matrix = np.vstack([sw_p * cumulative, sw_v * np.eye(h) / dt, sw_a * difference / dt**2])
    rhs = np.concatenate([sw_p * (ref - x0), sw_v * ref_v, sw_a * first / dt**2])
    limit = problem.v_max[coordinate] * dt
    result = scipy.optimize.lsq_linear(
        matrix, rhs, bounds=(-limit, limit), method="bvls", tol=1e-14, lsmr_tol=None
    )
    assert result.success
    return x0 + cumulative @ result.x


def test_active_velocity_limit_matches_bounded_least_squares(backend: Backend) -> None:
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
    expected[:, 0, 0] = _velocity_increment_lsq(problem, 0)
    v = kinematics(problem, expected)[0][:, 0, 0]
    assert np.sum(v >= v_max[0] - 1e-9) >= 3  # the limit is active
    expected_objective = modelled_cost(problem, expected, np.zeros(0))
    solution = backend.make().solve(problem)
    check_solution(backend, problem, solution, expected, expected_objective)


def test_separation_projection_closed_form(backend: Backend) -> None:
    # Tracking only, no limits: each step is the projection of the two references onto
    # n . (x_0 - x_1) >= d, i.e. both move (d - g_k) / 2 apart along n = +x. Its multiplier
    # w_pos (d - g_k) is far below w_slack, so no slack is used.
    h, d_min = 6, 0.3
    rng = np.random.default_rng(10)
    gap = np.linspace(0.05, 0.25, h)
    centre = rng.uniform(-0.2, 0.2, size=(h, D))
    ref = np.repeat(centre[:, None, :], 2, axis=1)
    ref[:, 0, 0] += gap / 2
    ref[:, 1, 0] -= gap / 2
    problem = make_problem(
        ref[0], ref, v_max=OPEN, a_max=OPEN, min_distance=d_min, w_pos=2.0, w_vel=0.0, w_acc=0.0
    )
    np.testing.assert_allclose(problem.normals[:, 0], np.broadcast_to([1.0, 0.0, 0.0], (h, 3)))
    expected = ref.copy()
    expected[:, 0, 0] += (d_min - gap) / 2
    expected[:, 1, 0] -= (d_min - gap) / 2
    expected_objective = float(np.sum(2.0 * 2 * ((d_min - gap) / 2) ** 2))
    solution = backend.make().solve(problem)
    check_solution(backend, problem, solution, expected, expected_objective)
    np.testing.assert_allclose(separations(problem, solution.positions)[:, 0], d_min, atol=1e-6)


def test_separation_with_slack_closed_form(backend: Backend) -> None:
    # Two agents 0.05 m apart at rest, to stay put but keep 0.3 m: w_slack makes them part as
    # fast as v_max allows (0.05 m per step each) until the gap is met at k = 3, where each
    # has moved 0.125 m. Slack 0.15 at k = 1, 0.05 at k = 2, 0 after.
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
    np.testing.assert_allclose(problem.normals[:, 0], np.broadcast_to([-1.0, 0.0, 0.0], (h, 3)))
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
    solution = backend.make().solve(problem)
    check_solution(backend, problem, solution, expected, expected_objective)


# ----------------------------------------------------------------------------- dense reference


def _affine_maps(problem: HorizonProblem) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Positions, velocities and accelerations as ``(T, c)`` with ``quantity = T z + c``.

    ``z = (x_1[0][0], ..., x_H[M-1][d-1], s_1[0], ..., s_H[P-1])`` (shape ``T``: ``(H, M,
    d, n)``), built step by step from ``x_0 = q0`` and ``v_0 = qd0``.
    """
    h, m, d, pairs = problem.horizon, problem.num_agents, problem.dof, problem.num_pairs
    n = h * m * d + h * pairs
    pos_t = np.zeros((h, m, d, n))
    pos_t[..., : h * m * d] = np.eye(h * m * d).reshape(h, m, d, h * m * d)
    pos_c = np.zeros((h, m, d))
    prev_t, prev_c = np.zeros((m, d, n)), problem.q0
    vel_prev_t, vel_prev_c = np.zeros((m, d, n)), problem.qd0
    vel_t, vel_c = np.zeros_like(pos_t), np.zeros_like(pos_c)
    acc_t, acc_c = np.zeros_like(pos_t), np.zeros_like(pos_c)
    for k in range(h):
        vel_t[k] = (pos_t[k] - prev_t) / problem.dt
        vel_c[k] = (pos_c[k] - prev_c) / problem.dt
        acc_t[k] = (vel_t[k] - vel_prev_t) / problem.dt
        acc_c[k] = (vel_c[k] - vel_prev_c) / problem.dt
        prev_t, prev_c = pos_t[k], pos_c[k]
        vel_prev_t, vel_prev_c = vel_t[k], vel_c[k]
    return {"x": (pos_t, pos_c), "v": (vel_t, vel_c), "a": (acc_t, acc_c)}


def _dense_qp(
    problem: HorizonProblem,
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray]:
    """The horizon QP as dense ``min 1/2 z'Qz + g'z + c  s.t.  G z <= r``."""
    h, m, d, pairs = problem.horizon, problem.num_agents, problem.dof, problem.num_pairs
    maps = _affine_maps(problem)
    n = h * m * d + h * pairs
    big_q, g, c = np.zeros((n, n)), np.zeros(n), 0.0
    targets = {"x": problem.ref_pos, "v": problem.ref_vel, "a": np.zeros_like(problem.ref_pos)}
    weights = {"x": problem.w_pos, "v": problem.w_vel, "a": problem.w_acc}
    for name, (t, offset) in maps.items():
        t2 = t.reshape(-1, n)
        r = (offset - targets[name]).ravel()  # residual = t2 z + r
        big_q += 2.0 * weights[name] * t2.T @ t2
        g += 2.0 * weights[name] * t2.T @ r
        c += weights[name] * float(r @ r)
    slack = np.arange(h * m * d, n)
    big_q[slack, slack] += problem.w_slack_quad
    g[slack] += problem.w_slack
    rows, rhs = [], []

    def at_most(t: np.ndarray, offset: np.ndarray, limit: np.ndarray) -> None:
        # t z + offset <= limit, keeping only finite limits.
        t2, bound = t.reshape(-1, n), (limit - offset).ravel()
        keep = np.isfinite(bound)
        rows.append(t2[keep])
        rhs.append(bound[keep])

    shape = problem.ref_pos.shape
    for name, limit in (("v", problem.v_max), ("a", problem.a_max)):
        t, offset = maps[name]
        at_most(t, offset, np.broadcast_to(limit, shape))
        at_most(-t, -offset, np.broadcast_to(limit, shape))
    t, offset = maps["x"]
    at_most(t, offset, np.broadcast_to(problem.upper, shape))
    at_most(-t, -offset, np.broadcast_to(-problem.lower, shape))
    # -(n . (x_i - x_j) + s) <= -min_distance, and -s <= 0.
    for k, (p, (i, j)) in itertools.product(
        range(h), enumerate(itertools.combinations(range(m), 2))
    ):
        row = np.zeros(n)
        row -= problem.normals[k, p] @ t[k, i, :3] - problem.normals[k, p] @ t[k, j, :3]
        row[h * m * d + k * pairs + p] -= 1.0
        rows.append(row[None])
        rhs.append(np.array([-problem.min_distance]))
    rows.append(-np.eye(n)[slack])
    rhs.append(np.zeros(slack.size))
    return big_q, g, c, np.vstack(rows), np.concatenate(rhs)


def dense_solve(problem: HorizonProblem) -> tuple[np.ndarray, float]:
    """The optimum ``(positions, objective)`` by a dense primal active-set method, certified.

    A strictly feasible start comes from an LP (HiGHS through ``scipy.optimize.linprog``,
    with the right-hand side tightened by 1e-6); the active-set iteration (Nocedal and
    Wright, Algorithm 16.3) then solves the equality-constrained QP of its working set
    exactly at every step. Stationarity, primal and dual feasibility and complementarity of
    the result are asserted.
    """
    big_q, g, c, rows, rhs = _dense_qp(problem)
    n = g.size
    start = scipy.optimize.linprog(
        np.zeros(n), A_ub=rows, b_ub=rhs - 1e-6, bounds=(None, None), method="highs"
    )
    assert start.status == 0, start.message
    z = start.x
    working: list[int] = []
    for _ in range(1000):
        a_w = rows[working]
        kkt = np.block([[big_q, a_w.T], [a_w, np.zeros((len(working), len(working)))]])
        step = np.linalg.solve(kkt, np.concatenate([-(big_q @ z + g), np.zeros(len(working))]))
        p, lam = step[:n], step[n:]
        if np.max(np.abs(p)) <= 1e-11:
            if not working or lam.min() >= 0.0:
                break
            working.pop(int(np.argmin(lam)))
            continue
        increase = rows @ p
        room = np.maximum(rhs - rows @ z, 0.0)
        blocking = np.flatnonzero(increase > 1e-14)
        blocking = blocking[~np.isin(blocking, working)]
        ratios = room[blocking] / increase[blocking]
        if blocking.size and ratios.min() < 1.0:
            z = z + ratios.min() * p
            working.append(int(blocking[np.argmin(ratios)]))
        else:
            z = z + p
    else:
        raise AssertionError("the active-set method did not converge")
    multipliers = np.zeros(rhs.size)
    multipliers[working] = lam
    np.testing.assert_allclose(big_q @ z + g + rows.T @ multipliers, 0.0, atol=1e-8)
    assert np.all(rows @ z - rhs <= 1e-12) and np.all(multipliers >= 0.0)
    assert np.max(np.abs(rows[working] @ z - rhs[working]), initial=0.0) <= 1e-10  # complementary
    positions = z[: np.prod(problem.ref_pos.shape)].reshape(problem.ref_pos.shape)
    return positions, float(0.5 * z @ big_q @ z + g @ z + c)


def random_instance(seed: int, num_agents: int = 2, h: int = 6) -> HorizonProblem:
    """A random problem where velocity, acceleration, bound and separation rows are active.

    The agents start 0.4 m apart (with ``min_distance`` 0.3 m) and their references
    approach each other; the z references lie below the lower bound.
    """
    rng = np.random.default_rng(seed)
    q0 = np.array([[-0.2, 0.0, 0.32, 0.0], [0.2, 0.0, 0.32, 0.0]])[:num_agents]
    q0 = q0 + 0.02 * rng.normal(size=q0.shape)
    drift = rng.normal(scale=0.2, size=(num_agents, D))
    drift[:, 0] += np.array([0.4, -0.4])[:num_agents]  # towards each other
    ref = q0[None] + DT * np.arange(1, h + 1)[:, None, None] * drift[None]
    ref += 0.01 * rng.normal(size=ref.shape)
    ref[..., 2] = 0.28  # below the bound
    return make_problem(
        q0,
        ref,
        qd0=0.2 * rng.normal(size=(num_agents, D)),
        ref_vel=np.broadcast_to(drift, ref.shape),
        v_max=np.array([0.8, 0.3, 0.5, 1.0]),
        a_max=np.array([3.0, 3.0, 4.0, 20.0]),
        lower=np.array([-1.0, -1.0, 0.3, -np.inf]),
        upper=np.array([1.0, 1.0, 1.0, np.inf]),
        min_distance=0.3,
    )


@lru_cache(maxsize=8)
def dense_reference(seed: int) -> tuple[HorizonProblem, np.ndarray, float]:
    problem = random_instance(seed)
    positions, objective = dense_solve(problem)
    return problem, positions, objective


def test_random_instance_has_active_constraints() -> None:
    problem, x, _ = dense_reference(0)
    v, a = kinematics(problem, x)
    assert np.any(np.abs(v) >= problem.v_max - 1e-7)
    assert np.any(np.abs(a) >= problem.a_max - 1e-7)
    assert np.any(x[..., 2] <= problem.lower[2] + 1e-7)
    assert np.any(separations(problem, x) <= problem.min_distance + 1e-7)
    assert hard_violation(problem, x) <= 1e-9


@pytest.mark.parametrize("seed", [0, 2])
def test_matches_independent_dense_solve(backend: Backend, seed: int) -> None:
    problem, expected, expected_objective = dense_reference(seed)
    solution = backend.make().solve(problem)
    check_solution(backend, problem, solution, expected, expected_objective)


@pytest.mark.parametrize("seed", [0, 7])
def test_all_backends_agree(seed: int) -> None:
    solutions: dict[str, tuple[Backend, HorizonSolution]] = {}
    problem, expected, _ = dense_reference(seed)
    for candidate in BACKENDS:
        try:
            solver = candidate.make()
        except pytest.skip.Exception:
            continue
        solutions[candidate.name] = (candidate, solver.solve(problem))
    assert len(solutions) >= 2
    for (left, a), (right, b) in itertools.combinations(solutions.values(), 2):
        assert a.success and b.success
        tol = max(left.atol, right.atol, 1e-5)
        np.testing.assert_allclose(
            a.positions, b.positions, atol=tol, err_msg=f"{left.name} vs {right.name}"
        )
        assert a.objective == pytest.approx(b.objective, rel=max(left.rtol, right.rtol))
    for candidate, solution in solutions.values():
        np.testing.assert_allclose(solution.positions, expected, atol=max(candidate.atol, 1e-5))


# ----------------------------------------------------------------------------- updates


def test_in_place_update_equals_fresh_solve(backend: Backend) -> None:
    # One solver instance through a receding-horizon sequence that changes the linear cost,
    # the bounds, the separation normals, dt (so P), and which rows are open; every solve
    # must equal a fresh solver's.
    a, _, _ = dense_reference(0)
    b = random_instance(2)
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
        previous=dense_reference(0)[1],
    )
    slower = make_problem(a.q0, a.ref_pos, qd0=a.qd0, ref_vel=a.ref_vel, dt=0.08, min_distance=0.3)
    opened = make_problem(a.q0, a.ref_pos, qd0=a.qd0, v_max=OPEN, a_max=OPEN, min_distance=0.3)
    sequence = [a, b, b_next, slower, opened, b, a]
    cached = backend.make()
    for problem in sequence:
        solution = cached.solve(problem)
        fresh = backend.make().solve(problem)
        assert solution.success and fresh.success
        tol = max(backend.atol, 1e-6)
        np.testing.assert_allclose(solution.positions, fresh.positions, atol=tol)
        assert solution.objective == pytest.approx(fresh.objective, rel=backend.rtol, abs=1e-9)
        assert solution_quality(problem, solution)[1] <= backend.feas


def test_failure_returns_fallback_and_solver_recovers(backend: Backend) -> None:
    q0 = APART[:2]
    ref = np.broadcast_to(q0, (5, 2, D)).copy()
    lower = np.array([-0.5, -0.5, 0.2, -1.0])
    infeasible = make_problem(
        q0,
        ref,
        qd0=np.full((2, D), 10.0),
        v_max=np.full(D, 0.5),
        a_max=np.full(D, 1.0),
        lower=lower,
    )
    nan_ref = ref.copy()
    nan_ref[2, 1, 0] = np.nan
    not_finite = make_problem(q0, nan_ref, lower=lower)
    feasible = make_problem(q0, ref, lower=lower)
    solver = backend.make()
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


# ----------------------------------------------------------------------------- solution_quality


def _with_positions(problem: HorizonProblem, positions: np.ndarray) -> HorizonSolution:
    return HorizonSolution(True, positions, kinematics(problem, positions)[0])


def test_solution_quality_of_the_reference_is_zero() -> None:
    q0 = APART[:2]
    ref = q0[None] + DT * np.arange(1, 5)[:, None, None] * np.array([0.1, 0.0, 0.0, 0.2])
    problem = make_problem(
        q0, ref, qd0=np.broadcast_to([0.1, 0.0, 0.0, 0.2], (2, D)), ref_vel=np.zeros((4, 2, D))
    )
    objective, violation = solution_quality(problem, _with_positions(problem, ref))
    assert violation == 0.0
    assert objective == pytest.approx(modelled_cost(problem, ref, np.zeros(4)), abs=1e-12)


def test_solution_quality_measures_violations_in_row_units() -> None:
    q0 = np.zeros((1, D))
    x = np.zeros((2, 1, D))
    problem = make_problem(q0, x, upper=np.array([0.5, 1.0, 1.0, 1.0]), v_max=np.full(D, 1.0))
    x[:, 0, 0] = 0.6  # 0.1 m above the bound, but v_1 = 12 m/s against v_max = 1 m/s
    _, violation = solution_quality(problem, _with_positions(problem, x))
    assert violation == pytest.approx(11.0)
    x[:, 0, 0] = [0.04, 0.08]  # v = 0.8 m/s, a = (16, 0) m/s^2: only acceleration violated
    slow = make_problem(q0, x, v_max=np.full(D, 1.0), a_max=np.full(D, 10.0))
    assert solution_quality(slow, _with_positions(slow, x))[1] == pytest.approx(6.0)
    wide = make_problem(q0, x, upper=np.array([0.05, 1.0, 1.0, 1.0]))
    assert solution_quality(wide, _with_positions(wide, x))[1] == pytest.approx(0.03)
    assert hard_violation(wide, x) == pytest.approx(0.03)


def test_solution_quality_prices_separation_with_the_implied_slack() -> None:
    q0 = np.array([[0.0, 0.0, 0.3, 0.0], [0.1, 0.0, 0.3, 0.0]])
    x = np.broadcast_to(q0, (3, 2, D)).copy()
    x[1, 1, 0] = 0.5  # far enough at k = 2 only
    problem = make_problem(q0, x, min_distance=0.25, w_acc=0.0, w_vel=0.0)
    objective, violation = solution_quality(problem, _with_positions(problem, x))
    slack = np.maximum(0.25 - np.abs(x[:, 1, 0] - x[:, 0, 0]), 0.0)
    np.testing.assert_allclose(slack, [0.15, 0.0, 0.15])
    assert violation == 0.0
    assert objective == pytest.approx(modelled_cost(problem, x, slack), rel=1e-12)


def test_solution_quality_rejects_bad_positions() -> None:
    problem = make_problem(np.zeros((1, D)), np.zeros((3, 1, D)))
    bad = np.zeros((3, 1, D))
    bad[1, 0, 2] = np.nan
    assert solution_quality(problem, HorizonSolution(False, bad, bad)) == (np.inf, np.inf)
    with pytest.raises(HorizonProblemError, match="shape"):
        solution_quality(problem, HorizonSolution(True, np.zeros((2, 1, D)), np.zeros(1)))


# ----------------------------------------------------------------------------- cvxpy backend


def _cvxpy_class() -> type[HorizonSolver]:
    ep = _registered().get("cvxpy")
    if ep is None:
        pytest.skip("no 'cvxpy' horizon backend is registered")
    pytest.importorskip("cvxpy")
    return ep.load()


def test_cvxpy_rejects_unknown_solver_listing_installed_ones() -> None:
    cls = _cvxpy_class()
    import cvxpy

    with pytest.raises(ConfigError, match="NOT_A_SOLVER") as raised:
        cls(solver="NOT_A_SOLVER")
    for name in cvxpy.installed_solvers():
        assert name in str(raised.value)
    assert cls(solver="clarabel").solver == "CLARABEL"
    with pytest.raises(ConfigError, match="warm_start"):
        cls(solver_options={"warm_start": False})


def test_cvxpy_missing_raises_plugin_error(monkeypatch: pytest.MonkeyPatch) -> None:
    cls = _cvxpy_class()
    monkeypatch.setitem(sys.modules, "cvxpy", None)  # makes `import cvxpy` raise ImportError
    with pytest.raises(PluginError, match=r"pip install 'goc-solvers\[cvxpy\]'"):
        cls()


def test_cvxpy_builds_once_and_reuses_the_dpp_problem() -> None:
    solver = _cvxpy_class()()
    first, second = random_instance(4), random_instance(7)
    assert solver.solve(first).info["setup"] is True
    native = solver._native
    assert native is not None and native.problem.is_dcp(dpp=True)
    assert solver.solve(second).info["setup"] is False
    assert solver._native is native
    slower = make_problem(second.q0, second.ref_pos, dt=0.1, min_distance=0.3)
    assert solver.solve(slower).info["setup"] is True  # P changed: rebuilt


# ------------------------------------------------------------- separation pairs in range


def _team_apart() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Four agents: 0 and 1 heading into each other, 2 and 3 far from them and each other.

    Returns:
        ``q0``, the reference that drives 0 and 1 together, and the velocity limits.
    """
    q0 = np.array(
        [[0.0, 0.0, 0.3, 0.0], [0.25, 0.0, 0.3, 0.0], [3.0, 0.0, 0.3, 0.0], [0.0, 3.0, 0.3, 0.0]]
    )
    h = 8
    ref = np.repeat(q0[None], h, axis=0)
    ref[:, 0, 0] = np.linspace(0.02, 0.12, h)
    ref[:, 1, 0] = np.linspace(0.23, 0.13, h)
    return q0, ref, np.full(D, 0.5)


def test_pairs_in_range_keeps_exactly_the_pairs_that_can_meet() -> None:
    q0, ref, v_max = _team_apart()
    h = ref.shape[0]
    kept = pairs_in_range(q0, v_max, DT, h, 0.1)
    assert kept.tolist() == [[0, 1]]
    # the oracle: two agents at full speed towards each other for H steps stay apart
    reach = h * DT * np.linalg.norm(v_max[:3])
    for i, j in itertools.combinations(range(4), 2):
        gap = np.linalg.norm(q0[i, :3] - q0[j, :3])
        assert ([i, j] in kept.tolist()) == (gap - 2 * reach <= 0.1 + 1e-3)
    everyone = pairs_in_range(q0, np.full(D, 50.0), DT, h, 0.1)
    assert everyone.tolist() == [list(p) for p in itertools.combinations(range(4), 2)]


def test_leaving_out_pairs_out_of_range_does_not_change_the_solution(backend: Backend) -> None:
    q0, ref, v_max = _team_apart()
    h = ref.shape[0]
    common = {"v_max": v_max, "a_max": np.full(D, 8.0), "min_distance": 0.2}
    full = make_problem(q0, ref, **common)
    near = make_problem(q0, ref, pairs=pairs_in_range(q0, v_max, DT, h, 0.2), **common)
    assert near.num_pairs == 1 < full.num_pairs == 6
    a, b = backend.make().solve(full), backend.make().solve(near)
    assert a.success and b.success
    # the same optimum; interior-point backends stop within their tolerance of it, and the
    # full problem's extra slacks move where they stop (by about 1e-5 m)
    np.testing.assert_allclose(b.positions, a.positions, atol=max(backend.atol, 1e-4))
    # separation is active between 0 and 1, and every pair of the full problem holds
    gap = np.linalg.norm(b.positions[:, 0, :3] - b.positions[:, 1, :3], axis=-1)
    assert gap.min() == pytest.approx(0.2, abs=1e-3)
    _, violation = solution_quality(full, b)
    assert violation <= backend.feas


@pytest.mark.parametrize(
    "pairs", [[[1, 0]], [[0, 4]], [[-1, 2]], [[0, 2], [0, 1]], [[0, 1], [0, 1]]]
)
def test_bad_pairs_are_refused(pairs: list[list[int]]) -> None:
    q0, ref, _ = _team_apart()
    with pytest.raises(HorizonProblemError, match="pairs"):
        make_problem(q0, ref, pairs=np.array(pairs))

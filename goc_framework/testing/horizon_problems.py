"""Reference problems of the horizon slot and independent ways to their answers.

The known answers come from the problem's own math, never from the builder's matrices: a
consistent reference (the answer is the reference), closed forms for an active velocity
limit and for separation with and without slack, a bounded least-squares solve in velocity
increments (scipy BVLS, :func:`velocity_increment_lsq`), and an independent dense QP
(:func:`dense_solve`: an exact primal active-set method from an LP start, its KKT
conditions asserted). Feasibility and optimality of a solution are measured with
:func:`~goc_framework.planning.problems.horizon.solution_quality` from the problem alone,
and with :func:`hard_violation`, written out here.
"""

from __future__ import annotations

import itertools
from functools import lru_cache
from typing import Any

import numpy as np
import scipy.optimize

from goc_framework.planning.problems.horizon import (
    HorizonLimits,
    HorizonProblem,
    build_horizon_problem,
    solution_quality,
)
from goc_framework.planning.slots import HorizonSolution
from goc_framework.testing.backends import Backend

D = 4
"""Degrees of freedom per agent ``(x, y, z, theta)``."""
DT = 0.05
OPEN = np.full(D, np.inf)
LOOSE = np.full(D, 1e3)
APART = np.array(
    [[0.0, 0.0, 0.3, 0.0], [0.6, 0.2, 0.3, 0.1], [-0.4, 0.5, 0.4, -0.2]]
)  # pairwise >= 0.6 m apart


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
    **weights: Any,
) -> HorizonProblem:
    """A horizon problem from arrays (loose limits, open bounds, zero velocities by default)."""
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
    """The cost of the horizon problem, written out directly."""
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


def velocity_increment_lsq(problem: HorizonProblem, coordinate: int) -> np.ndarray:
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
    out: np.ndarray = x0 + cumulative @ result.x
    return out


# ----------------------------------------------------------------------------- dense reference


def affine_maps(problem: HorizonProblem) -> dict[str, tuple[np.ndarray, np.ndarray]]:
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


def dense_qp(
    problem: HorizonProblem,
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray]:
    """The horizon QP as dense ``min 1/2 z'Qz + g'z + c  s.t.  G z <= r``."""
    h, m, d, pairs = problem.horizon, problem.num_agents, problem.dof, problem.num_pairs
    maps = affine_maps(problem)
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
    rows: list[np.ndarray] = []
    rhs: list[np.ndarray] = []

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
    big_q, g, c, rows, rhs = dense_qp(problem)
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
    """:func:`random_instance` ``seed``, its optimal positions and objective (cached)."""
    problem = random_instance(seed)
    positions, objective = dense_solve(problem)
    return problem, positions, objective


def team_apart() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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

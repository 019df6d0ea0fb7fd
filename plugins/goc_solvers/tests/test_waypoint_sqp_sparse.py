"""The sparse model of the waypoint SQP: Jacobian, objective Hessian, QP matrices, answers.

The model (``goc_solvers.waypoint_sqp._Model``) keeps the constraint Jacobian and the
objective Hessian in fixed sparse structures; these tests hold them to the dense reference
built from the problem's terms (``WaypointProblem.jacobian``), to finite differences, and
to the dense formula ``H_f = E' blkdiag(H_s) E``, and the solver to problems with known
answers. No timing is asserted.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from typing import Any

import numpy as np
import pytest
import scipy.sparse as sp
from goc_solvers.waypoint_sqp import (
    _DENSE_MAX_VARS,
    SqpWaypointSolver,
    _Iterate,
    _Model,
    _start,
    _Sym,
)

from goc_framework import registry
from goc_framework.model.graph import with_workspaces
from goc_framework.model.task_file import load_task
from goc_framework.planning.assignment.candidates import WaypointContext, candidate
from goc_framework.planning.problems.nlp import cbar_hessian
from goc_framework.planning.problems.waypoint import WaypointOptions, WaypointProblem
from goc_framework.testing import waypoint_problems as ref


@cache
def stacking_8x2(assign: tuple[int, ...] | None = None) -> WaypointProblem:
    """``multi_stacking_8x2`` in the kinematic world (seed 0), all nodes remaining.

    ``assign=None`` gives every block to the agent whose base is nearest (feasible,
    ``n = 64``: PIQP's sparse solver); ``(0,) * 8`` sends one arm across the table (no
    grasp of the far blocks is in its reach: locally infeasible).
    """
    task = load_task("multi_stacking_8x2")
    world = registry.create("env", "kinematic")
    obs = world.reset(task, 0)
    task = with_workspaces(task, world.workspaces)
    keypoints = {k: np.asarray(v, float) for k, v in obs.keypoints.items()}
    ctx = WaypointContext(
        task, tuple(task.order), np.asarray(obs.q, float), keypoints, {}, WaypointOptions()
    )
    if assign is None:
        bases = np.array([a.base for a in task.agents])[:, :2]
        assign = tuple(
            int(np.argmin(np.linalg.norm(bases - keypoints[s.removeprefix("move_")][:2], axis=1)))
            for s in task.subtasks
        )
    cand = candidate(ctx, assign)
    assert cand is not None
    return cand.problem


def problems() -> list[WaypointProblem]:
    """A small (dense QP) and a larger (sparse QP) real problem."""
    return [ref.stacking("jittered", (1, 0, 1)), stacking_8x2()]


def points(prob: WaypointProblem, count: int = 3) -> list[np.ndarray]:
    """The heuristic start and random points near it."""
    rng = np.random.default_rng(3)
    w0 = _start(prob, prob.w_guess)
    return [w0] + [w0 + 0.05 * rng.normal(size=prob.n) for _ in range(count - 1)]


def dense_hessian(prob: WaypointProblem, w: np.ndarray) -> np.ndarray:
    """``E' blkdiag_s(cbar'') E`` with dense incidence ``E`` (the formula, written out)."""
    rows = []
    for j, path in enumerate(prob.paths.paths):
        prev = -1
        for v in path:
            cur = prob.index[(j, v)]
            rows.append((prev, cur, prob.q0[j]))
            prev = cur
    k = len(rows)
    inc = np.zeros((4 * k, prob.n))
    c = np.zeros(4 * k)
    for i, (a, b, q0) in enumerate(rows):
        inc[4 * i : 4 * i + 4, b : b + 4] += np.eye(4)
        if a >= 0:
            inc[4 * i : 4 * i + 4, a : a + 4] -= np.eye(4)
        else:
            c[4 * i : 4 * i + 4] = q0
    blocks = cbar_hessian((inc @ w - c).reshape(k, 4), prob.scale, prob.delta)
    hd = np.zeros((4 * k, 4 * k))
    for i in range(k):
        hd[4 * i : 4 * i + 4, 4 * i : 4 * i + 4] = blocks[i]
    return inc.T @ hd @ inc


def test_the_problems_take_the_dense_and_the_sparse_qp_path() -> None:
    small, large = problems()
    assert small.n <= _DENSE_MAX_VARS < large.n


@pytest.mark.parametrize("index", [0, 1])
def test_sparse_jacobian_matches_the_dense_reference_of_the_terms(index: int) -> None:
    prob = problems()[index]
    w_build, *others = points(prob)
    model = _Model(prob, w_build)
    np.testing.assert_array_equal(model.j0.toarray(), prob.jacobian(w_build))
    np.testing.assert_array_equal(model.g0, prob.constraints(w_build))
    for w in [w_build, *others]:
        g, jac = model.rows_and_jacobian(w)
        assert sp.issparse(jac)
        assert jac.shape == (prob.m, prob.n)
        # the structure holds every entry the terms can produce, and no more than they map
        assert jac.nnz == model.j0.nnz
        np.testing.assert_allclose(jac.toarray(), prob.jacobian(w), rtol=0.0, atol=1e-13)
        np.testing.assert_allclose(g, prob.constraints(w), rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(model.rows(w), g, rtol=0.0, atol=0.0)


@pytest.mark.parametrize("index", [0, 1])
def test_sparse_jacobian_matches_finite_differences(index: int) -> None:
    prob = problems()[index]
    w_build, w = points(prob, 2)
    model = _Model(prob, w_build)
    _, jac = model.rows_and_jacobian(w)
    h = 1e-6
    fd = np.empty((prob.m, prob.n))
    for i in range(prob.n):
        e = np.zeros(prob.n)
        e[i] = h
        fd[:, i] = (model.rows(w + e) - model.rows(w - e)) / (2 * h)
    np.testing.assert_allclose(jac.toarray(), fd, rtol=0.0, atol=1e-6)


@pytest.mark.parametrize("index", [0, 1])
def test_sparse_objective_hessian_matches_the_dense_formula(index: int) -> None:
    prob = problems()[index]
    w_build, *others = points(prob)
    model = _Model(prob, w_build)
    rng = np.random.default_rng(5)
    for w in [w_build, *others]:
        dense = dense_hessian(prob, w)
        hess = model.objective_hessian(w)
        assert sp.issparse(hess)
        # bitwise: every entry is a sum of at most two blocks, as in the dense product
        np.testing.assert_array_equal(hess.toarray(), dense)
        curv = rng.normal(size=(prob.n, prob.n))
        curv = curv + curv.T
        before = curv.copy()
        np.testing.assert_array_equal(model.plus_objective_hessian(w, curv), dense + curv)
        np.testing.assert_array_equal(curv, before)


def test_sparse_objective_hessian_matches_finite_differences_of_the_gradient() -> None:
    prob = stacking_8x2()
    w = points(prob, 2)[1]
    hess = _Model(prob, w).objective_hessian(w).toarray()
    h = 1e-6
    fd = np.empty((prob.n, prob.n))
    for i in range(prob.n):
        e = np.zeros(prob.n)
        e[i] = h
        fd[:, i] = (prob.gradient(w + e) - prob.gradient(w - e)) / (2 * h)
    np.testing.assert_allclose(hess, fd, rtol=1e-5, atol=1e-4 * np.max(np.abs(hess)))


@pytest.mark.parametrize("size_extra", [0, 7])
def test_upper_triangle_is_the_csc_of_the_dense_upper_triangle(size_extra: int) -> None:
    rng = np.random.default_rng(2)
    nb = 9
    b = rng.normal(size=(nb, nb))
    b[rng.random((nb, nb)) < 0.4] = 0.0
    size = nb + size_extra
    full = np.zeros((size, size))
    full[:nb, :nb] = b
    want = sp.csc_matrix(np.triu(full))
    got = _Sym(b).upper(size)
    assert got.shape == (size, size)
    np.testing.assert_array_equal(got.indptr, want.indptr)
    np.testing.assert_array_equal(got.indices, want.indices)
    np.testing.assert_array_equal(got.data, want.data)
    np.testing.assert_array_equal(_Sym(b).full(size), full)


def test_elastic_rows_are_the_jacobian_and_minus_identity() -> None:
    prob = stacking_8x2()
    w = points(prob, 1)[0]
    model = _Model(prob, w)
    cur = _Iterate(w, prob.objective(w), prob.gradient(w), model.g0, model.j0)
    seen: dict[str, sp.csc_matrix] = {}
    solver = SqpWaypointSolver()
    inner = solver._qp

    class Spy:
        name = "spy"

        def solve(self, p: _Sym, c: np.ndarray, g: sp.csc_matrix, *rest: np.ndarray) -> Any:
            seen["g"] = g
            return inner.solve(p, c, g, *rest)

    solver._qp = Spy()
    n, m = prob.n, prob.m
    b = _Sym(np.eye(n))
    res = solver._elastic(b, cur, 10.0, np.full(n, -1.0), np.full(n, 1.0))
    assert res.status == "solved"
    want = sp.csc_matrix(np.hstack([model.j0.toarray(), -np.eye(m)]))
    got = seen["g"]
    assert got.shape == (m, n + m)
    np.testing.assert_array_equal(got.indptr, want.indptr)
    np.testing.assert_array_equal(got.indices, want.indices)
    np.testing.assert_array_equal(got.data, want.data)


@pytest.mark.parametrize("qp", ["piqp", "clarabel"])
@pytest.mark.parametrize(
    "make", [ref.grasp_box, ref.reach_sphere, ref.distance_sphere, ref.free_node_between]
)
def test_known_answers(make: Callable[[], ref.Known], qp: str) -> None:
    known = make()
    prob = known.problem
    sol = SqpWaypointSolver(qp=qp).solve(prob, prob.w_guess)
    assert sol.success
    assert sol.objective == pytest.approx(known.f_star, abs=ref.OPT_ABS)
    mask = np.ones(prob.n, bool) if known.check is None else known.check
    np.testing.assert_allclose(sol.w[mask], known.w_star[mask], atol=1e-4)


@pytest.mark.parametrize("qp", ["piqp", "clarabel"])
def test_larger_problem_reaches_the_slsqp_reference(qp: str) -> None:
    prob = stacking_8x2()
    sol = SqpWaypointSolver(qp=qp).solve(prob, prob.w_guess)
    assert sol.success
    assert sol.info["status"] == "converged"
    slsqp = registry.create("waypoint", "slsqp").solve(prob, prob.w_guess)
    assert slsqp.success
    assert sol.objective <= slsqp.objective * (1 + ref.OPT_REL) + 1e-9

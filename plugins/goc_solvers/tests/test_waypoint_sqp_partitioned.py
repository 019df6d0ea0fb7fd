"""The partitioned quasi-Newton curvature of the waypoint SQP (``hessian="partitioned"``).

``C = 1e-6 I + sum_t E_t' B_t E_t`` over the nonlinear terms ``t`` (``E_t`` selects the
term's operand columns of ``w``, ``B_t`` a small BFGS block): these tests hold the sparse
``P = H_f + C`` to the dense sum written out by hand, the block updates to symmetry,
positive definiteness and the secant equation, and the solver to the optimum that
``hessian="structured"`` reaches. No timing is asserted.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from goc_solvers import waypoint_sqp
from goc_solvers.waypoint_sqp import (
    _CURV_INIT,
    _DENSE_MAX_VARS,
    SqpWaypointSolver,
    _bfgs_blocks,
    _Model,
    _Partition,
    _start,
)
from test_waypoint_sqp_sparse import stacking_8x2

from goc_framework.errors import ConfigError
from goc_framework.planning.problems.waypoint import WaypointProblem
from goc_framework.testing import waypoint_problems as ref


def problems() -> list[WaypointProblem]:
    """A small (dense QP) and a larger (sparse QP) real problem."""
    return [ref.stacking("jittered", (1, 0, 1)), stacking_8x2()]


def selection(cols: np.ndarray, n: int) -> np.ndarray:
    """The dense ``E_t``: ``(E_t w)_p = w[cols[p]]``."""
    e = np.zeros((len(cols), n))
    e[np.arange(len(cols)), cols] = 1.0
    return e


def random_spd(rng: np.random.Generator, d: int, dyadic: bool = False) -> np.ndarray:
    """A random symmetric positive definite ``d x d`` matrix (multiples of 1/16: dyadic)."""
    a = rng.integers(-4, 5, size=(d, d)) / 4.0 if dyadic else rng.normal(size=(d, d))
    return a @ a.T + d * np.eye(d)


def with_shared_columns(model: _Model) -> None:
    """Make the model's first nonlinear term read some of its columns twice.

    The term's ``E_t`` then selects a column of ``w`` in two rows (as two operand maps on
    the same waypoint do), and ``E_t' B_t E_t`` must sum ``B_t``'s entries there.
    """
    wc = model.nl_wcols[0]
    model.nl_wcols[0] = np.concatenate([wc, wc[:3], wc[1:2]])


def test_the_problems_have_nonlinear_terms_and_take_both_qp_paths() -> None:
    small, large = problems()
    assert small.n <= _DENSE_MAX_VARS < large.n
    for prob in (small, large):
        assert _Model(prob, _start(prob, prob.w_guess)).nonlinear


@pytest.mark.parametrize("index", [0, 1])
@pytest.mark.parametrize("shared", [False, True])
def test_sparse_p_is_the_dense_sum_written_out(index: int, shared: bool) -> None:
    prob = problems()[index]
    w = _start(prob, prob.w_guess)
    model = _Model(prob, w)
    if shared:
        with_shared_columns(model)
    rng = np.random.default_rng(index)
    # dyadic values everywhere: every partial sum is exact, so any summation order agrees
    hv = rng.integers(-8, 9, size=len(model.h_flat)) / 16.0
    model._hessian_values = lambda _w: hv  # type: ignore[method-assign]
    hf = np.zeros((prob.n, prob.n))
    np.add.at(hf, (model.h_rows, model.h_cols), hv)
    hf = 0.5 * (hf + hf.T)  # the structure is symmetric; the values need not be here
    hv[:] = hf[model.h_rows, model.h_cols]
    part = _Partition(model)
    blocks = [random_spd(rng, len(wc), dyadic=True) for wc in model.nl_wcols]
    part.set_blocks(blocks)
    want = hf + _CURV_INIT * np.eye(prob.n)
    for wc, blk in zip(model.nl_wcols, blocks, strict=True):
        e = selection(wc, prob.n)
        want += e.T @ blk @ e
    p = part.hessian(w)
    np.testing.assert_array_equal(p.full(prob.n), want)
    upper = p.upper(prob.n)
    assert upper.has_sorted_indices
    np.testing.assert_array_equal(upper.toarray(), np.triu(want))
    # the elastic QP's blkdiag(P, 0)
    extra = prob.m
    big = np.zeros((prob.n + extra, prob.n + extra))
    big[: prob.n, : prob.n] = want
    np.testing.assert_array_equal(p.full(prob.n + extra), big)
    np.testing.assert_array_equal(p.upper(prob.n + extra).toarray(), np.triu(big))


@pytest.mark.parametrize("index", [0, 1])
def test_sparse_p_with_the_true_objective_hessian(index: int) -> None:
    prob = problems()[index]
    w = _start(prob, prob.w_guess)
    model = _Model(prob, w)
    part = _Partition(model)
    rng = np.random.default_rng(7)
    blocks = [random_spd(rng, len(wc)) for wc in model.nl_wcols]
    part.set_blocks(blocks)
    want = model.objective_hessian(w).toarray() + _CURV_INIT * np.eye(prob.n)
    for wc, blk in zip(model.nl_wcols, blocks, strict=True):
        e = selection(wc, prob.n)
        want += e.T @ blk @ e
    np.testing.assert_allclose(part.hessian(w).full(prob.n), want, rtol=1e-15, atol=1e-15)
    # before any update: P = H_f + 1e-6 I (every B_t = 1e-6 I adds to the diagonal)
    fresh = _Partition(model)
    init = model.objective_hessian(w).toarray() + _CURV_INIT * np.eye(prob.n)
    for wc in model.nl_wcols:
        e = selection(wc, prob.n)
        init += e.T @ (_CURV_INIT * np.eye(len(wc))) @ e
    np.testing.assert_allclose(fresh.hessian(w).full(prob.n), init, rtol=1e-15, atol=0.0)


def secant_pairs(rng: np.random.Generator, t: int, d: int) -> tuple[np.ndarray, np.ndarray]:
    """Random pairs: positive curvature, ``s'y <= 0``, tiny ``s'y``, zero ``s`` and ``y``."""
    s = rng.normal(size=(t, d))
    h = rng.normal(size=(t, d, d))
    y = np.einsum("tij,tkj,tk->ti", h, h, s)  # y = H s, H = h h' >= 0
    kind = rng.integers(0, 5, size=t)
    y[kind == 1] *= -1.0  # s'y < 0
    y[kind == 2] = rng.normal(size=(int(np.sum(kind == 2)), d))  # either sign
    y[kind == 3] = 0.0  # an inactive term (lam_t = 0)
    s[kind == 4] = 0.0  # a term whose operands did not move
    return s, y


@pytest.mark.parametrize("scaled", [False, True])
def test_block_updates_stay_symmetric_positive_definite(scaled: bool) -> None:
    rng = np.random.default_rng(1)
    t, d = 40, 5
    blocks = np.broadcast_to(_CURV_INIT * np.eye(d), (t, d, d)).copy()
    fresh = np.full(t, True) if scaled else None
    for _ in range(60):
        s, y = secant_pairs(rng, t, d)
        before = blocks.copy()
        done = _bfgs_blocks(blocks, s, y, fresh)
        sy = np.einsum("ti,ti->t", s, y)
        assert not np.any(done & (sy <= 0.0))
        np.testing.assert_array_equal(blocks[~done], before[~done])
        # the secant equation B+ s = y where updated
        bs = np.einsum("tij,tj->ti", blocks[done], s[done])
        np.testing.assert_allclose(bs, y[done], rtol=1e-6, atol=1e-9 * np.max(np.abs(y)))
        np.testing.assert_array_equal(blocks, np.swapaxes(blocks, 1, 2))
        assert np.all(np.linalg.eigvalsh(blocks) > 0.0)


def test_shanno_phua_start_scales_the_first_update() -> None:
    d = 4
    blocks = (_CURV_INIT * np.eye(d))[None].copy()
    fresh = np.array([True])
    s = np.array([[1.0, 0.0, 0.0, 0.0]])
    y = np.array([[3.0, 0.0, 0.0, 0.0]])  # curvature 3 along s
    _bfgs_blocks(blocks, s, y, fresh)
    np.testing.assert_allclose(blocks[0], 3.0 * np.eye(d))
    assert not fresh[0]


def test_blocks_stay_positive_definite_over_real_solves(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[np.ndarray] = []
    raw = _Partition.update

    def spy(self: _Partition, *args: Any) -> None:
        raw(self, *args)
        seen.extend(self.blocks())

    monkeypatch.setattr(_Partition, "update", spy)
    for prob in [*problems(), ref.distance_min_sphere().problem, ref.out_of_reach()]:
        SqpWaypointSolver(hessian="partitioned").solve(prob, prob.w_guess)
    assert seen
    moved = 0
    for blk in seen:
        np.testing.assert_array_equal(blk, blk.T)
        assert np.min(np.linalg.eigvalsh(blk)) > 0.0
        moved += not np.array_equal(blk, _CURV_INIT * np.eye(len(blk)))
    assert moved  # some block learnt curvature


def test_secant_pairs_are_the_terms_own(monkeypatch: pytest.MonkeyPatch) -> None:
    """``y_t = (J_t(w+) - J_t(w))' lam_t`` from the dense Jacobian of the term's rows."""
    prob = stacking_8x2()
    rng = np.random.default_rng(5)
    w = _start(prob, prob.w_guess)
    wp = w + 0.01 * rng.normal(size=prob.n)
    lam = rng.uniform(0.0, 2.0, size=prob.m)
    model = _Model(prob, w)
    part = _Partition(model)
    pairs: list[tuple[np.ndarray, np.ndarray]] = []

    def keep(blocks: np.ndarray, s: np.ndarray, y: np.ndarray, *_: Any) -> np.ndarray:
        pairs.extend(zip(s, y, strict=True))
        return np.zeros(len(s), dtype=bool)

    monkeypatch.setattr(waypoint_sqp, "_bfgs_blocks", keep)
    _, _, v0 = model.evaluate(w)
    _, _, v1 = model.evaluate(wp)
    np.testing.assert_array_equal(v0, model.nl0)
    part.update(wp - w, lam, v0, v1)
    order = [int(t) for _, ids, _, _ in part.groups for t in ids]
    assert len(pairs) == len(order)
    for t, (s_t, y_t) in zip(order, pairs, strict=True):
        term, r0, r1, _ = model.nonlinear[t]
        cols = model.nl_wcols[t]
        e = selection(cols, prob.n)
        jw = term.jacobian(wp, prob.n) - term.jacobian(w, prob.n)  # rows x n
        np.testing.assert_allclose(s_t, e @ (wp - w), rtol=0.0, atol=0.0)
        # the term reads each column once here, so E_t' y_t is the w-gradient difference
        np.testing.assert_allclose(e.T @ y_t, jw.T @ lam[r0:r1], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("qp", ["piqp", "clarabel"])
@pytest.mark.parametrize(
    "make",
    [
        ref.grasp_box,
        ref.reach_sphere,
        ref.distance_sphere,
        ref.distance_min_sphere,
        ref.free_node_between,
    ],
)
def test_known_answers(make: Callable[[], ref.Known], qp: str) -> None:
    known = make()
    prob = known.problem
    sol = SqpWaypointSolver(qp=qp, hessian="partitioned").solve(prob, prob.w_guess)
    assert sol.success
    assert sol.objective == pytest.approx(known.f_star, abs=ref.OPT_ABS)
    mask = np.ones(prob.n, bool) if known.check is None else known.check
    np.testing.assert_allclose(sol.w[mask], known.w_star[mask], atol=1e-4)


@pytest.mark.parametrize("qp", ["piqp", "clarabel"])
@pytest.mark.parametrize("index", [0, 1])
def test_reaches_the_structured_optimum(qp: str, index: int) -> None:
    prob = problems()[index]
    want = SqpWaypointSolver(qp=qp).solve(prob, prob.w_guess)
    got = SqpWaypointSolver(qp=qp, hessian="partitioned").solve(prob, prob.w_guess)
    assert want.success and got.success
    assert got.info["status"] == "converged"
    assert got.info["hessian"] == "partitioned"
    assert got.objective == pytest.approx(want.objective, rel=1e-6)
    np.testing.assert_allclose(got.w, want.w, atol=1e-4)


def test_locally_infeasible_problem_is_declared_so() -> None:
    prob = ref.out_of_reach()
    sol = SqpWaypointSolver(hessian="partitioned").solve(prob, prob.w_guess)
    assert not sol.success
    assert sol.info["status"] == "infeasible"


def test_unknown_hessian_lists_the_choices() -> None:
    with pytest.raises(ConfigError) as err:
        SqpWaypointSolver(hessian="nonsense")
    text = str(err.value)
    for name in ("structured", "bfgs", "partitioned"):
        assert name in text

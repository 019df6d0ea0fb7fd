"""Waypoint slot backend: a line-search SQP on native QP solvers (PIQP or Clarabel).

Iteration ``k`` at ``w_k`` solves the QP in the step ``d``::

    min_d  1/2 d' B_k d + grad f(w_k)' d
    s.t.   g(w_k) + J(w_k) d <= 0,
           max(lower - w_k, -d_max) <= d <= min(upper - w_k, d_max),

with multipliers ``lam >= 0`` of the linearised rows (``d_max = 1`` [m, rad] caps steps along
segments, where the surrogate is nearly linear), and moves to ``w_k + alpha d`` with an
Armijo backtracking line search on the l1 merit function::

    phi(w) = f(w) + nu * sum_i max(0, g_i(w)),   nu raised to 1.5 max(lam) when below 1.1 max(lam).

A rejected full step first gets one second-order correction (the QP again, with the rows
``g(w_k + d) - J d + J p <= 0``) against the Maratos effect on curved rows (reach spheres,
distances); then ``alpha`` shrinks by safeguarded quadratic interpolation.

When the linearisation is infeasible (or the QP solver fails) the elastic QP::

    min_{d, t}  1/2 d' B_k d + grad f' d + nu * sum(t)   s.t.  g + J d <= t,  t >= 0, bounds

is solved instead, with ``nu >= 100 (1 + |grad f|_inf)``, and keeps being used while its
slack ``t`` is nonzero. It always has a solution; at a stationary point with ``t != 0`` the
penalty grows 100-fold (up to ``1e8``), then the problem is declared locally infeasible
(``success=False``). With ``stall_exit`` (the default) it is declared so as soon as a
100-fold penalty left ``max(t)`` where it was (``max(t) >= (1 - 1e-6) max(t_prev)`` at two
stationary points in a row): a larger penalty only re-solves the same QP at the same point
(the candidates an assignment search rejects are of that kind, and each further elastic QP
of one costs as much as a whole feasible solve).

The Hessian model ``B_k`` is positive definite. ``hessian="structured"`` is::

    B_k = H_f(w_k) + C_k,

where ``H_f`` is the exact Hessian of the waypoint surrogate objective (the sum over path
segments of ``cbar(a, b) = sqrt(|S (b - a)|^2 + delta^2) - delta``; with ``e = S (b - a)`` and
``r = sqrt(|e|^2 + delta^2)``, ``d^2 cbar / d(b - a)^2 = S (I / r - e e' / r^3) S``, positive
definite for ``delta > 0``), built from the problem's paths, ``q0``, ``scale`` and ``delta``;
``C_k`` is a BFGS estimate of the constraint curvature ``sum_i lam_i Hess g_i`` from the
secant pairs ``s = w_{k+1} - w_k``, ``y = (J(w_{k+1}) - J(w_k))' lam``, started at
``1e-6 I``; pairs with ``s'y <= 0`` (concave rows) are skipped, so ``C_k`` stays positive
definite. ``hessian="bfgs"`` instead uses a Powell-damped BFGS model of the whole Lagrangian
Hessian from the callbacks only (about twice the iterations on these problems).

The default, ``hessian="partitioned"``, keeps ``B_k = H_f(w_k) + C_k`` but partitions ``C_k``
by terms (Griewank-Toint partitioned BFGS)::

    C_k = 1e-6 I + sum_t E_t' B_t E_t,

summed over the nonlinear terms ``t`` (affine ones have no curvature): ``E_t`` selects the
term's operand columns of ``w`` (``z_t = E_t w + c_t``, a column read by two operand maps
selected twice) and ``B_t`` is a dense ``d_t x d_t`` BFGS estimate of the term's
``sum_{r in t} lam_r Hess_z phi_r``, started at ``1e-6 I`` and updated from its own secant
pair ``s_t = E_t s``, ``y_t = (J_t(w_{k+1}) - J_t(w_k))' lam_t`` (``J_t = d phi_t / d z_t``,
``lam_t`` the QP multipliers of the term's rows); a pair with
``s_t' y_t <= 1e-8 |s_t| |y_t|`` (a concave row, a term with no multiplier or that did not
move) is skipped, so every ``B_t`` stays positive definite. ``C_k`` then has the sparsity of
the terms' operand blocks, and ``B_k`` the fixed pattern of ``H_f``, those blocks and the
diagonal, scattered sparse once per solve (see :class:`_Partition`): the QP solvers factorise
a sparse ``P`` instead of a dense one. On the planner's problems it reaches the optimum of
``"structured"`` (objectives within ``4e-11`` relative) in as many iterations, while a QP at
``n = 400`` costs about 5 ms instead of 50-170 ms once the dense estimate has filled in.

Rows of the constraints whose class declares ``affine = True`` (among the primitives
``grasp``, ``at``, ``above``, ``height``, ``tilt``) are evaluated once per problem and then as
``A w + b``; the other rows call their constraint. The Jacobian ``J`` is sparse: its
structure (the columns each term's operands read) is fixed once per solve, the affine rows'
values with it, and each iteration refreshes the other rows' values in place; ``H_f`` is
scattered from the segments' ``4 x 4`` blocks into a fixed sparse structure. The QP solvers
get ``J``, the elastic rows ``[J, -I]`` and the upper triangle of ``B_k`` as sparse matrices
(the values and the structure, explicit zeros left out, that the dense matrices have), so
the iterates do not depend on this representation beyond rounding in products with ``J``.
With ``"structured"`` and ``"bfgs"`` ``C_k`` (and so ``B_k``) is dense; with
``"partitioned"`` ``B_k`` is sparse (its fixed pattern, explicit zeros kept).

The iteration stops (``"converged"``) when ``|d|_inf <= tol``, when the predicted merit
decrease ``-Dphi(w_k; d) <= 1e-3 tol (1 + |phi(w_k)|)``, or when after a full step the KKT
residual with the QP's multipliers (stationarity, feasibility, complementarity) is below
``tol``. Whatever the reason it stopped, ``success`` is ``problem.violation(w) <= feas_tol``.
QPs with more than 48 variables use PIQP's sparse solver, smaller ones its dense solver.

:meth:`SqpWaypointSolver.solve_within` bounds one solve: a CPU-time deadline, an iteration
cap and ``elastic_limit``, the number of iterations in a row whose linearisation had no
feasible step (elastic QP with nonzero slack) after which the problem is declared locally
infeasible.
"""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import clarabel
import numpy as np
import piqp
import scipy.sparse as sp

from goc_framework.interfaces.options import choice_param, flag_param, integer_param, real_param
from goc_framework.model.constraints import is_affine
from goc_framework.planning.problems.nlp import cbar_hessian
from goc_framework.planning.problems.waypoint import WaypointProblem
from goc_framework.planning.slots import SolveLimits, WaypointSolution, WaypointSolver

log = logging.getLogger(__name__)

D = 4
"""Dimension of one waypoint ``(x, y, z, theta)``."""

_ARMIJO = 1e-4
_MIN_ALPHA = 1e-6
_NU_MAX = 1e8
_MAX_STEP = 1.0
"""Cap on every component of the QP step [m, rad]; the surrogate is nearly linear along a
segment, so an uncapped Newton step there can be kilometres long."""
_NU_ELASTIC = 100.0
_STALL = 1.0 - 1e-6
"""Elastic slack ratio after a 100-fold penalty that counts as unchanged (``stall_exit``)."""
_SLACK_TOL = 1e-8
_CURV_INIT = 1e-6
_QP_EPS = 1e-9
_PART_EPS = 1e-8
"""Relative curvature ``s_t' y_t > eps |s_t| |y_t|`` a term's secant pair needs (partitioned)."""
_PART_SCALED_START = False
"""Whether a term's ``B_t`` is rescaled to ``(y_t' y_t / s_t' y_t) I`` at its first update."""
_DENSE_MAX_VARS = 48
"""QPs with more variables use PIQP's sparse solver (the elastic QP has ``n + m``)."""
_NO_LIMITS = SolveLimits()
_HESSIANS = ("structured", "bfgs", "partitioned")
"""The Hessian models of :class:`SqpWaypointSolver`."""


def _start(problem: WaypointProblem, w0: np.ndarray) -> np.ndarray:
    """``w0`` with non-finite entries taken from ``problem.w_guess`` (else 0), in the bounds."""
    w = np.asarray(w0, dtype=float).reshape(problem.n)
    guess = problem.w_guess if len(problem.w_guess) == problem.n else np.zeros(problem.n)
    w = np.where(np.isfinite(w), w, np.where(np.isfinite(guess), guess, 0.0))
    return np.clip(w, problem.lower, problem.upper)


@dataclass
class _QpResult:
    """Outcome of one QP.

    Attributes:
        status: ``"solved"``, ``"infeasible"`` or ``"failed"``.
        x: The solution (zeros unless solved).
        lam: Multipliers ``>= 0`` of the rows ``G x <= h``.
        mu: Multipliers of the bounds, signed: ``> 0`` at an upper, ``< 0`` at a lower bound
            (so that ``P x + c + G' lam + mu = 0``).
    """

    status: str
    x: np.ndarray
    lam: np.ndarray
    mu: np.ndarray


@functools.lru_cache(maxsize=8)
def _upper_pattern(nb: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The upper triangle of an ``(nb, nb)`` matrix in column-major (CSC) order.

    Returns:
        ``(flat, rows, cols)``: the C-order flat index, the row (``int32``) and the column
        of every entry ``(i, j)``, ``i <= j``, sorted by column, then row.
    """
    cols, rows = np.tril_indices(nb)
    flat = rows * nb + cols
    for a in (flat, rows, cols):
        a.flags.writeable = False
    return flat, rows.astype(np.int32), cols


class _Sym:
    """A dense symmetric block ``B`` of the QP Hessian ``P = blkdiag(B, 0)``.

    The QP solvers read ``P`` as its upper triangle in CSC form without explicit zeros
    (the matrix ``scipy.sparse.csc_matrix(np.triu(P))`` has), built once from ``B``
    without forming ``P``, or as the dense ``P``.
    """

    def __init__(self, dense: np.ndarray) -> None:
        self.dense = dense
        self._upper: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def upper(self, size: int) -> sp.csc_matrix:
        """The upper triangle of ``P`` (``size >= len(B)`` variables), zeros left out."""
        if self._upper is None:
            nb = self.dense.shape[0]
            flat, rows, cols = _upper_pattern(nb)
            vals = np.take(self.dense, flat)
            keep = vals != 0.0
            counts = np.bincount(cols[keep], minlength=nb)
            self._upper = (vals[keep], rows[keep], counts)
        data, indices, counts = self._upper
        indptr = np.zeros(size + 1, dtype=np.int32)
        np.cumsum(counts, out=indptr[1 : len(counts) + 1])
        indptr[len(counts) + 1 :] = indptr[len(counts)]
        return sp.csc_matrix((data, indices, indptr), shape=(size, size))

    def full(self, size: int) -> np.ndarray:
        """The dense ``P`` with ``size`` variables."""
        nb = self.dense.shape[0]
        if size == nb:
            return self.dense
        p = np.zeros((size, size))
        p[:nb, :nb] = self.dense
        return p


def _csc_nonzero(mat: sp.csr_matrix) -> sp.csc_matrix:
    """``mat`` in canonical CSC form without explicit zeros (as from a dense matrix)."""
    out = mat.tocsc()
    out.eliminate_zeros()
    out.sort_indices()
    return out


class _PiqpQp:
    """``min 1/2 x'Px + c'x  s.t.  G x <= h,  lo <= x <= hi`` with PIQP.

    The dense solver for small QPs, the sparse one above ``_DENSE_MAX_VARS`` variables
    (given the sparse matrices as they are, no dense copy).
    """

    name = "piqp"

    def solve(
        self,
        p: _Sym | _SparseSym,
        c: np.ndarray,
        g: sp.csc_matrix,
        h: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
    ) -> _QpResult:
        """Solve the QP; ``lam`` are the multipliers of the rows of ``G``.

        Args:
            p: The Hessian's nonzero leading block.
            c: The linear term (its length is the number of variables).
            g: The rows ``G`` (CSC, no explicit zeros).
            h: Their right-hand side.
            lo: Lower bounds of ``x`` (``-inf``: none).
            hi: Upper bounds of ``x`` (``inf``: none).
        """
        k = g.shape[0]
        nx = len(c)
        solver: Any
        if nx <= _DENSE_MAX_VARS:
            solver = piqp.DenseSolver()
            pm: Any = np.asfortranarray(p.full(nx))
            gm: Any = np.asfortranarray(g.toarray()) if k else None
        else:
            solver = piqp.SparseSolver()
            pm = p.upper(nx)
            gm = g if k else None
        solver.settings.verbose = False
        solver.settings.eps_abs = _QP_EPS
        solver.settings.eps_rel = 0.1 * _QP_EPS
        if k:
            solver.setup(pm, c, None, None, gm, np.full(k, -np.inf), h, lo, hi)
        else:
            solver.setup(pm, c, None, None, None, None, None, lo, hi)
        status = solver.solve()
        res = solver.result
        lam = np.maximum(np.asarray(res.z_u, dtype=float), 0.0) if k else np.zeros(0)
        mu = np.asarray(res.z_bu, dtype=float) - np.asarray(res.z_bl, dtype=float)
        if status == piqp.PIQP_SOLVED:
            return _QpResult("solved", np.asarray(res.x, dtype=float), lam, mu)
        state = "infeasible" if status == piqp.PIQP_PRIMAL_INFEASIBLE else "failed"
        return _QpResult(state, np.zeros(nx), lam, mu)


class _ClarabelQp:
    """The same QP with Clarabel: rows ``[G; I; -I] x + s = [h; hi; -lo]``, ``s >= 0``."""

    name = "clarabel"

    def __init__(self) -> None:
        self.settings = clarabel.DefaultSettings()
        self.settings.verbose = False
        self.settings.tol_gap_abs = _QP_EPS
        self.settings.tol_gap_rel = _QP_EPS
        self.settings.tol_feas = _QP_EPS

    def solve(
        self,
        p: _Sym | _SparseSym,
        c: np.ndarray,
        g: sp.csc_matrix,
        h: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
    ) -> _QpResult:
        """Solve the QP; ``lam`` are the multipliers of the rows of ``G`` (see :class:`_PiqpQp`)."""
        n, k = len(c), g.shape[0]
        up, dn = np.isfinite(hi), np.isfinite(lo)
        eye = sp.identity(n, format="csr")
        a = _csc_nonzero(sp.vstack([g, eye[up], -eye[dn]], format="csr"))
        b = np.concatenate([h, hi[up], -lo[dn]])
        if a.shape[0] == 0:
            try:
                x = np.linalg.solve(p.full(n), -c)
                return _QpResult("solved", x, np.zeros(0), np.zeros(n))
            except np.linalg.LinAlgError:
                return _QpResult("failed", np.zeros(n), np.zeros(0), np.zeros(n))
        solver = clarabel.DefaultSolver(
            p.upper(n), c, a, b, [clarabel.NonnegativeConeT(a.shape[0])], self.settings
        )
        sol = solver.solve()
        z = np.asarray(sol.z, dtype=float)
        lam = np.maximum(z[:k], 0.0)
        n_up = int(np.count_nonzero(up))
        mu = np.zeros(n)
        mu[up] += z[k : k + n_up]
        mu[dn] -= z[k + n_up :]
        status = sol.status
        if status in (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved):
            return _QpResult("solved", np.asarray(sol.x, dtype=float), lam, mu)
        infeasible = (
            clarabel.SolverStatus.PrimalInfeasible,
            clarabel.SolverStatus.AlmostPrimalInfeasible,
        )
        state = "infeasible" if status in infeasible else "failed"
        return _QpResult(state, np.zeros(n), lam, mu)


_QP_BACKENDS: dict[str, Callable[[], _PiqpQp | _ClarabelQp]] = {
    "piqp": _PiqpQp,
    "clarabel": _ClarabelQp,
}


class _Model:
    """Fast evaluation of one problem's rows, their sparse Jacobian and ``H_f``.

    The constraint rows keep the order of :meth:`WaypointProblem.constraints`. The
    Jacobian's sparsity structure (CSR, rows sorted by column) comes from the terms' operand
    maps once per problem; every entry of a term's ``d phi / d z`` lands at a precomputed
    position of the data array (entries of two operands read from the same columns are
    summed in operand order). Affine rows are stored as ``A w + b`` after one evaluation,
    their Jacobian values fixed; the others call their constraint. The objective Hessian has
    the fixed structure of the segment incidence: each segment's ``4 x 4`` block is
    scattered (with its signs) into precomputed positions.

    Attributes:
        m: The number of rows.
        g0: ``g(w)`` at the build point.
        j0: ``J(w)`` there (CSR).
        nonlinear: ``(term, first row, end row, z columns read from w or None: all)`` of
            every nonlinear term, in row order.
        nl_wcols: Per nonlinear term, the columns of ``w`` its operand columns ``z_t`` read
            (in operand order; a column read by two maps appears twice): ``E_t``.
        nl0: The nonlinear terms' ``d phi_t / d z_t`` at the build point (the layout of
            :meth:`evaluate`'s ``v``).
    """

    def __init__(self, problem: WaypointProblem, w: np.ndarray) -> None:
        self.problem = problem
        n = problem.n
        self.n = n
        values: list[np.ndarray] = []
        e_rows: list[int] = []
        e_cols: list[int] = []
        e_nl: list[bool] = []
        ent_vals: list[np.ndarray] = []
        self.nonlinear: list[tuple[Any, int, int, np.ndarray | None]] = []
        self.nl_wcols: list[np.ndarray] = []
        nl_vals: list[np.ndarray] = []
        row = 0
        for term in problem.terms:
            z = term.z(w)
            val = np.atleast_1d(np.asarray(term.constraint.value(z), dtype=float))
            rows = len(val)
            jz = np.asarray(term.constraint.jacobian(z), dtype=float).reshape(rows, -1)
            zcols: list[int] = []
            wcols: list[int] = []
            col = 0
            for mp in term.maps:
                if mp.start >= 0:
                    zcols.extend(range(col, col + mp.dim))
                    wcols.extend(range(mp.start, mp.start + mp.dim))
                col += mp.dim
            # the z columns read from w, in operand order (None: all of them)
            zc = None if len(zcols) == jz.shape[1] else np.asarray(zcols, dtype=np.intp)
            width = len(wcols)
            for r in range(row, row + rows):
                e_rows.extend([r] * width)
            e_cols.extend(wcols * rows)
            ent_vals.append(jz.ravel() if zc is None else jz[:, zc].ravel())
            affine = is_affine(term.constraint)
            e_nl.extend([not affine] * (rows * width))
            if not affine:
                self.nonlinear.append((term, row, row + rows, zc))
                self.nl_wcols.append(np.asarray(wcols, dtype=np.intp))
                nl_vals.append(ent_vals[-1])
            values.append(val)
            row += rows
        self.m = m = row
        self.g0 = np.concatenate(values) if values else np.zeros(0)
        self.nl0 = np.concatenate(nl_vals) if nl_vals else np.zeros(0)
        e_vals = np.concatenate(ent_vals) if ent_vals else np.zeros(0)
        width = max(n, 1)
        keys, pos = np.unique(
            np.asarray(e_rows, dtype=np.intp) * width + np.asarray(e_cols, dtype=np.intp),
            return_inverse=True,
        )
        self.nnz = nnz = len(keys)
        self.jac_indices = (keys % width).astype(np.int32)
        self.jac_indptr = np.zeros(m + 1, dtype=np.int32)
        self.jac_indptr[1:] = np.cumsum(np.bincount(keys // width, minlength=m))
        self.nl_pos = pos[np.asarray(e_nl, dtype=bool)]
        data0 = np.zeros(nnz)
        np.add.at(data0, pos, e_vals)
        self.j0 = self.jacobian(data0)
        self.a_data = data0.copy()
        self.a_data[self.nl_pos] = 0.0
        self.a_lin = self.jacobian(self.a_data)
        self.nl_rows = np.zeros(m, dtype=bool)
        for _, r0, r1, _ in self.nonlinear:
            self.nl_rows[r0:r1] = True
        self.b_lin = np.where(self.nl_rows, 0.0, self.g0 - self.a_lin @ w)
        self._segments(problem)

    def jacobian(self, data: np.ndarray) -> sp.csr_matrix:
        """The ``(m, n)`` matrix with the Jacobian's structure and the values ``data``."""
        return sp.csr_matrix(
            (data, self.jac_indices, self.jac_indptr), shape=(self.m, self.n), copy=False
        )

    def _segments(self, problem: WaypointProblem) -> None:
        """The segments ``(a, b)`` and the positions of their blocks in ``H_f``'s structure.

        ``H_f = E' blkdiag(H_s) E`` with ``E w - c`` the stacked differences ``b - a`` adds
        ``H_s`` at ``(b, b)`` and, when ``a`` is a waypoint (not ``q0``), at ``(a, a)`` and
        ``-H_s`` at ``(a, b)`` and ``(b, a)``.
        """
        n = problem.n
        seg_a: list[int] = []
        seg_b: list[int] = []
        owner: list[int] = []
        for j, path in enumerate(problem.paths.paths):
            prev = -1
            for v in path:
                cur = problem.index[(j, v)]
                seg_a.append(prev)
                seg_b.append(cur)
                owner.append(j)
                prev = cur
        k = len(seg_b)
        self.k = k
        self.scale = np.asarray(problem.scale, dtype=float)
        self.delta = float(problem.delta)
        a = np.asarray(seg_a, dtype=np.intp)
        b = np.asarray(seg_b, dtype=np.intp)
        self.has_a = a >= 0
        off = np.arange(D)
        self.seg_bi = (b[:, None] + off).ravel()
        self.seg_ai = (np.where(self.has_a, a, 0)[:, None] + off).ravel()
        q0 = np.asarray(problem.q0, dtype=float).reshape(-1, D)
        first = q0[np.asarray(owner, dtype=np.intp)] if k else np.zeros((0, D))
        self.seg_c = np.where(self.has_a[:, None], 0.0, first).ravel()
        self.seg_fixed = np.repeat(~self.has_a, D)
        # entries of the blocks in the order (b, b), (a, a), (a, b), (b, a); p, q row-major
        aa = a[self.has_a]
        bb = b[self.has_a]
        r_blk = np.concatenate([b, aa, aa, bb])
        c_blk = np.concatenate([b, aa, bb, aa])
        width = max(n, 1)
        rows = np.broadcast_to(r_blk[:, None, None] + off[None, :, None], (len(r_blk), D, D))
        cols = np.broadcast_to(c_blk[:, None, None] + off[None, None, :], (len(c_blk), D, D))
        keys, self.h_pos = np.unique((rows * width + cols).ravel(), return_inverse=True)
        self.h_flat = keys
        self.h_rows = (keys // width).astype(np.int32)
        self.h_cols = (keys % width).astype(np.int32)

    def rows(self, w: np.ndarray) -> np.ndarray:
        """``g(w)``."""
        g = self.a_lin @ w + self.b_lin
        for term, r0, r1, _ in self.nonlinear:
            g[r0:r1] = term.constraint.value(term.z(w))
        return g

    def rows_and_jacobian(self, w: np.ndarray) -> tuple[np.ndarray, sp.csr_matrix]:
        """``(g(w), J(w))``; ``J`` has the model's structure, its values refreshed."""
        g, jac, _ = self.evaluate(w)
        return g, jac

    def evaluate(self, w: np.ndarray) -> tuple[np.ndarray, sp.csr_matrix, np.ndarray]:
        """``(g(w), J(w), v(w))``: :meth:`rows_and_jacobian` and the nonlinear terms' values.

        ``v`` stacks, term by term in the order of :attr:`nonlinear`, each nonlinear term's
        ``d phi_t / d z_t`` restricted to the operand columns read from ``w`` (those of
        :attr:`nl_wcols`), row-major: the layout of :attr:`nl0`.
        """
        g = self.a_lin @ w + self.b_lin
        vals: list[np.ndarray] = []
        for term, r0, r1, zc in self.nonlinear:
            z = term.z(w)
            g[r0:r1] = term.constraint.value(z)
            jz = np.asarray(term.constraint.jacobian(z), dtype=float).reshape(r1 - r0, -1)
            vals.append(jz.ravel() if zc is None else jz[:, zc].ravel())
        data = self.a_data.copy()
        nl = np.concatenate(vals) if vals else np.zeros(0)
        if vals:
            np.add.at(data, self.nl_pos, nl)
        return g, self.jacobian(data), nl

    def _hessian_values(self, w: np.ndarray) -> np.ndarray:
        """The values of ``H_f(w)`` at the positions ``h_flat`` of its structure."""
        diff = w[self.seg_bi] - np.where(self.seg_fixed, 0.0, w[self.seg_ai]) - self.seg_c
        blocks = cbar_hessian(diff.reshape(self.k, D), self.scale, self.delta)
        inner = blocks[self.has_a].ravel()
        weights = np.concatenate([blocks.ravel(), inner, -inner, -inner])
        return np.bincount(self.h_pos, weights=weights, minlength=len(self.h_flat))

    def objective_hessian(self, w: np.ndarray) -> sp.csr_matrix:
        """``H_f(w) = E' blkdiag_s(S (I / r_s - e_s e_s' / r_s^3) S) E`` (CSR, ``(n, n)``)."""
        n = len(w)
        if self.k == 0:
            return sp.csr_matrix((n, n))
        return sp.csr_matrix((self._hessian_values(w), (self.h_rows, self.h_cols)), shape=(n, n))

    def plus_objective_hessian(self, w: np.ndarray, dense: np.ndarray) -> np.ndarray:
        """``dense + H_f(w)`` as a new dense array (``dense`` is not changed)."""
        out = np.array(dense, dtype=float, order="C")
        if self.k:
            out.reshape(-1)[self.h_flat] += self._hessian_values(w)
        return out


@dataclass
class _Iterate:
    """One SQP iterate: ``w`` with ``f``, ``grad f``, ``g`` and ``J`` (CSR) there."""

    w: np.ndarray
    f: float
    grad: np.ndarray
    g: np.ndarray
    jac: sp.csr_matrix
    _jac_qp: sp.csc_matrix | None = None

    def jac_qp(self) -> sp.csc_matrix:
        """``J`` as the QP solvers read it (CSC without explicit zeros), built once."""
        if self._jac_qp is None:
            self._jac_qp = _csc_nonzero(self.jac)
        return self._jac_qp


def _bfgs_blocks(
    blocks: np.ndarray,
    s: np.ndarray,
    y: np.ndarray,
    fresh: np.ndarray | None = None,
    eps: float = _PART_EPS,
) -> np.ndarray:
    """BFGS updates of a stack of small symmetric positive definite blocks, in place.

    For every block ``t`` with ``s_t' y_t > eps |s_t| |y_t|`` (and ``s_t' y_t > 0``)::

        B_t <- B_t + y_t y_t' / (s_t' y_t) - (B_t s_t)(B_t s_t)' / (s_t' B_t s_t),

    the others are left as they are (a pair with ``s_t' y_t <= 0`` would make ``B_t``
    indefinite; a term that did not move or has no multiplier has ``s_t' y_t = 0``). The
    update keeps ``B_t`` symmetric (both corrections are exact outer products) and, in exact
    arithmetic, positive definite; an update whose result has a smallest eigenvalue
    ``<= 0`` in floating point (an ill-conditioned ``B_t``) is discarded as well. A block
    flagged in ``fresh`` is first replaced by ``(y_t' y_t / s_t' y_t) I`` (the Shanno-Phua
    scaling of the initial matrix) and the flag cleared.

    Args:
        blocks: ``(T, d, d)`` symmetric positive definite ``B_t``, changed in place.
        s: ``(T, d)`` steps ``s_t``.
        y: ``(T, d)`` gradient differences ``y_t``.
        fresh: ``(T,)`` flags of the blocks still at their initial value, changed in place
            (``None``: no scaling).
        eps: Relative curvature threshold of the skip rule.

    Returns:
        ``(T,)`` flags of the blocks that were updated.
    """
    sy = np.einsum("ti,ti->t", s, y)
    norms = np.linalg.norm(s, axis=1) * np.linalg.norm(y, axis=1)
    ok = (sy > eps * norms) & (sy > 0.0)
    if not np.any(ok):
        return ok
    idx = np.flatnonzero(ok)
    st, yt, syt = s[idx], y[idx], sy[idx]
    if fresh is not None:
        scale = idx[fresh[idx]]
        if len(scale):
            d = blocks.shape[1]
            gamma = np.einsum("ti,ti->t", y[scale], y[scale]) / sy[scale]
            blocks[scale] = gamma[:, None, None] * np.eye(d)
            fresh[scale] = False
    bt = blocks[idx]
    bs = np.einsum("tij,tj->ti", bt, st)
    sbs = np.einsum("ti,ti->t", st, bs)
    good = sbs > 0.0
    bt[good] += (
        yt[good, :, None] * yt[good, None, :] / syt[good, None, None]
        - bs[good, :, None] * bs[good, None, :] / sbs[good, None, None]
    )
    # rounding can leave an ill-conditioned update indefinite: keep the old block then
    good &= np.linalg.eigvalsh(bt)[:, 0] > 0.0
    blocks[idx[good]] = bt[good]
    ok[idx[~good]] = False
    return ok


class _SparseSym:
    """A sparse symmetric block ``B`` of the QP Hessian ``P = blkdiag(B, 0)``.

    Given as the upper triangle of ``B`` in CSC form (sorted indices; explicit zeros of its
    fixed structure are kept), read by the QP solvers as the upper triangle of ``P`` or as
    the dense ``P`` (the interface of :class:`_Sym`).
    """

    def __init__(self, upper: sp.csc_matrix) -> None:
        self._upper = upper

    def upper(self, size: int) -> sp.csc_matrix:
        """The upper triangle of ``P`` (``size >= len(B)`` variables)."""
        u = self._upper
        nb = u.shape[0]
        if size == nb:
            return u
        indptr = np.empty(size + 1, dtype=u.indptr.dtype)
        indptr[: nb + 1] = u.indptr
        indptr[nb + 1 :] = u.indptr[-1]
        return sp.csc_matrix((u.data, u.indices, indptr), shape=(size, size))

    def full(self, size: int) -> np.ndarray:
        """The dense ``P`` with ``size`` variables."""
        u = self._upper.tocoo()
        p = np.zeros((size, size))
        p[u.col, u.row] = u.data
        p[u.row, u.col] = u.data
        return p


class _Partition:
    """Griewank-Toint partitioned BFGS model of the constraint curvature, and ``P``.

    The curvature of the Lagrangian's constraint part ``sum_i lam_i Hess g_i(w)`` is the sum
    over the nonlinear terms ``t`` of ``E_t' (sum_{r in t} lam_r Hess_z phi_r) E_t``, where
    ``z_t = E_t w + c_t`` are the term's operand columns read from ``w`` (``E_t`` selects
    the columns ``w[nl_wcols[t]]``; a column read by two operand maps appears twice) and
    the affine terms contribute nothing. The model is::

        C = 1e-6 I + sum_t E_t' B_t E_t,

    with ``B_t`` a dense ``d_t x d_t`` BFGS matrix (``d_t = len(nl_wcols[t])``) updated
    from its own secant pair ``s_t = E_t s``, ``y_t = (J_t(w+) - J_t(w))' lam_t`` (``J_t``
    the term's rows' ``d phi / d z_t``, ``lam_t`` their multipliers) by :func:`_bfgs_blocks`.
    Every ``B_t`` starts at ``1e-6 I`` (the start of the dense model of
    ``hessian="structured"``, so that the two agree until the first update) and, when
    ``scaled_start``, is rescaled to ``(y_t' y_t / s_t' y_t) I`` at its first accepted pair
    (Shanno-Phua; off by default: the planner's nonlinear terms are reach spheres, whose
    ``Hess_z phi = (I - u u') / r`` has rank 2 in a 4-dimensional operand, so a scaled
    identity puts curvature on the heading and the radial direction, and on the captured
    planner problems it changed no outcome). Pairs with too little curvature are skipped,
    not Powell-damped: damping would give a concave row (the hole of a workspace shell)
    positive curvature it does not have, and it also changed no outcome there.

    ``P = H_f(w) + C`` has the fixed sparse structure (the union of ``H_f``'s, of the blocks
    ``nl_wcols[t] x nl_wcols[t]`` and of the diagonal), computed once per solve; its upper
    triangle in CSC order is scattered (summing coincident entries) from ``H_f``'s values,
    the blocks and the diagonal without dense intermediates.

    Attributes:
        n: The number of variables.
        widths: ``d_t`` per nonlinear term, in the order of ``_Model.nonlinear``.
    """

    def __init__(self, model: _Model, scaled_start: bool | None = None) -> None:
        if scaled_start is None:
            scaled_start = _PART_SCALED_START
        n = model.n
        self.n = n
        self.model = model
        self.widths = [len(wc) for wc in model.nl_wcols]
        width = np.asarray(self.widths, dtype=np.intp)
        # element variables (the stacked z_t), grouped by width: group (d, ids) holds the
        # blocks of the terms ids, its elements are [lo, lo + len(ids) d), term-major
        order = np.argsort(width, kind="stable")
        order = order[width[order] > 0]
        offset = np.zeros(len(width), dtype=np.intp)
        offset[order] = np.cumsum(width[order]) - width[order]
        self.size = int(np.sum(width))
        self.elem_w = (
            np.concatenate([model.nl_wcols[t] for t in order])
            if len(order)
            else np.zeros(0, dtype=np.intp)
        )
        self.groups: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
        for d in np.unique(width[order]):
            ids = order[width[order] == d]
            blocks = np.broadcast_to(_CURV_INIT * np.eye(d), (len(ids), d, d)).copy()
            self.groups.append((int(d), ids, blocks, np.full(len(ids), scaled_start)))
        # the entries of Model.evaluate's v: row r of term t, element p -> (r, offset_t + p)
        r0 = np.asarray([t[1] for t in model.nonlinear], dtype=np.intp)
        count = (np.asarray([t[2] for t in model.nonlinear], dtype=np.intp) - r0) * width
        term = np.repeat(np.arange(len(width), dtype=np.intp), count)
        k = np.arange(len(term), dtype=np.intp) - (np.cumsum(count) - count)[term]
        self.entry_row = r0[term] + k // width[term]
        self.entry_elem = offset[term] + k % width[term]
        self._structure(model)

    def _structure(self, model: _Model) -> None:
        """The upper-triangle CSC structure of ``P`` and where every source entry lands."""
        n = self.n
        h_rows = np.asarray(model.h_rows, dtype=np.intp) if model.k else np.zeros(0, np.intp)
        h_cols = np.asarray(model.h_cols, dtype=np.intp) if model.k else np.zeros(0, np.intp)
        self.h_keep = h_rows <= h_cols
        b_rows: list[np.ndarray] = []
        b_cols: list[np.ndarray] = []
        lo = 0
        for d, ids, _, _ in self.groups:
            cols = self.elem_w[lo : lo + len(ids) * d].reshape(len(ids), d)
            b_rows.append(np.broadcast_to(cols[:, :, None], (len(ids), d, d)).ravel())
            b_cols.append(np.broadcast_to(cols[:, None, :], (len(ids), d, d)).ravel())
            lo += len(ids) * d
        br = np.concatenate(b_rows) if b_rows else np.zeros(0, dtype=np.intp)
        bc = np.concatenate(b_cols) if b_cols else np.zeros(0, dtype=np.intp)
        self.b_keep = br <= bc
        diag = np.arange(n, dtype=np.intp)
        rows = np.concatenate([h_rows[self.h_keep], br[self.b_keep], diag])
        cols = np.concatenate([h_cols[self.h_keep], bc[self.b_keep], diag])
        keys, self.pos = np.unique(cols * max(n, 1) + rows, return_inverse=True)
        self.nnz = len(keys)
        self.indices = (keys % max(n, 1)).astype(np.int32)
        self.indptr = np.zeros(n + 1, dtype=np.int32)
        np.cumsum(np.bincount(keys // max(n, 1), minlength=n), out=self.indptr[1:])
        self._diag = np.full(n, _CURV_INIT)

    def blocks(self) -> list[np.ndarray]:
        """``B_t`` per nonlinear term (copies; an empty ``(0, 0)`` block where ``d_t = 0``)."""
        out = [np.zeros((0, 0)) for _ in self.widths]
        for _, ids, blocks, _ in self.groups:
            for t, blk in zip(ids, blocks, strict=True):
                out[int(t)] = blk.copy()
        return out

    def set_blocks(self, values: list[np.ndarray]) -> None:
        """Set every ``B_t`` (symmetric positive definite, ``d_t x d_t``; for tests)."""
        for _, ids, blocks, fresh in self.groups:
            for k, t in enumerate(ids):
                blocks[k] = values[int(t)]
            fresh[:] = False

    def _block_values(self) -> np.ndarray:
        """Every ``B_t``'s entries, group by group, term-major, row-major."""
        parts = [blocks.ravel() for _, _, blocks, _ in self.groups]
        return np.concatenate(parts) if parts else np.zeros(0)

    def hessian(self, w: np.ndarray) -> _SparseSym:
        """``P = H_f(w) + 1e-6 I + sum_t E_t' B_t E_t`` (its upper triangle, CSC)."""
        model = self.model
        hv = model._hessian_values(w)[self.h_keep] if model.k else np.zeros(0)
        weights = np.concatenate([hv, self._block_values()[self.b_keep], self._diag])
        data = np.bincount(self.pos, weights=weights, minlength=self.nnz)
        n = self.n
        return _SparseSym(sp.csc_matrix((data, self.indices, self.indptr), shape=(n, n)))

    def update(self, s: np.ndarray, lam: np.ndarray, v_old: np.ndarray, v_new: np.ndarray) -> None:
        """BFGS-update every ``B_t`` with ``s_t = E_t s`` and ``y_t = (J_t(w+) - J_t(w))' lam_t``.

        Args:
            s: The step ``w+ - w``.
            lam: The QP multipliers of the rows.
            v_old: The terms' ``d phi / d z`` at ``w`` (:meth:`_Model.evaluate`'s ``v``).
            v_new: The same at ``w+``.
        """
        if not self.size:
            return
        y = np.bincount(
            self.entry_elem,
            weights=(v_new - v_old) * lam[self.entry_row],
            minlength=self.size,
        )
        sz = s[self.elem_w]
        lo = 0
        for d, ids, blocks, fresh in self.groups:
            hi = lo + len(ids) * d
            _bfgs_blocks(
                blocks,
                sz[lo:hi].reshape(len(ids), d),
                y[lo:hi].reshape(len(ids), d),
                fresh,
            )
            lo = hi


class SqpWaypointSolver(WaypointSolver):
    """Line-search SQP with an l1 merit function, warm-started from ``w0``.

    ``solution.info`` holds ``status`` (``"converged"``, ``"max_iter"``, ``"line_search"``,
    ``"infeasible"``, ``"qp_failed"``, ``"error"`` or, from :meth:`solve_until` and
    :meth:`solve_within` with a deadline, ``"deadline"``), ``qp``, ``hessian``,
    ``qp_solves``, ``elastic_steps`` and the final ``penalty`` ``nu``.

    Args:
        max_iter: SQP iteration limit (each solves one or two QPs, plus at most one
            second-order correction).
        tol: Stop when the step ``|d|_inf`` [m, rad] is below this, or the predicted merit
            decrease is below ``1e-3 * tol`` relative to the merit.
        feas_tol: Max violation accepted as feasible [m].
        qp: QP backend: ``"piqp"`` (PIQP's dense or sparse solver) or ``"clarabel"``.
        hessian: ``"partitioned"`` (the default: exact objective Hessian plus a
            constraint-curvature estimate of one small BFGS block per nonlinear term, a
            sparse QP Hessian), ``"structured"`` (the same with one dense BFGS estimate)
            or ``"bfgs"`` (damped BFGS of the whole Lagrangian Hessian).
        stall_exit: Declare local infeasibility when raising the elastic penalty 100-fold
            left the elastic slack ``max(t)`` [m] unchanged (instead of raising it up to
            ``1e8``).

    Raises:
        ConfigError: ``qp`` or ``hessian`` is not one of the names above, ``max_iter`` is
            not an integer >= 1, or a tolerance is not a finite number > 0.
    """

    name = "sqp"

    def __init__(
        self,
        max_iter: int = 50,
        tol: float = 1e-7,
        feas_tol: float = 1e-4,
        qp: str = "piqp",
        hessian: str = "partitioned",
        stall_exit: bool = True,
    ) -> None:
        self.max_iter = integer_param("max_iter", max_iter)
        self.tol = real_param("tol", tol, low=0.0, strict=True)
        self.feas_tol = real_param("feas_tol", feas_tol, low=0.0, strict=True)
        self.qp = choice_param("qp", qp, _QP_BACKENDS)
        self.hessian = choice_param("hessian", hessian, _HESSIANS)
        self.stall_exit = flag_param("stall_exit", stall_exit)
        self._qp = _QP_BACKENDS[qp]()

    def solve(self, problem: WaypointProblem, w0: np.ndarray) -> WaypointSolution:
        """Minimise ``f(w)`` s.t. ``g(w) <= 0`` and the bounds, from ``w0``."""
        return self._solve(problem, w0, _NO_LIMITS)

    def solve_until(
        self, problem: WaypointProblem, w0: np.ndarray, deadline: float
    ) -> WaypointSolution:
        """:meth:`solve`, stopped at a CPU-time deadline (status ``"deadline"``).

        It stops before any iteration after the first that would start with
        ``time.thread_time() >= deadline`` [s].
        """
        return self._solve(problem, w0, SolveLimits(deadline=deadline))

    def solve_within(
        self, problem: WaypointProblem, w0: np.ndarray, limits: SolveLimits
    ) -> WaypointSolution:
        """:meth:`solve` within per-call limits.

        - ``limits.deadline``: as :meth:`solve_until` (status ``"deadline"``,
          ``finished=False``).
        - ``limits.max_iter``: at most ``min(limits.max_iter, self.max_iter)`` iterations
          (status ``"max_iter"``, ``finished=True``).
        - ``limits.elastic_limit``: stop with status ``"infeasible"`` (``finished=True``;
          ``success`` is ``False`` unless the last iterate happens to be feasible) once
          that many iterations in a row had a linearisation without a feasible step (an
          elastic QP whose slack stayed nonzero), before the line search of the last one.

        With no limit set it is :meth:`solve`; with only a deadline, :meth:`solve_until`.

        Raises:
            ConfigError: ``limits.max_iter`` or ``limits.elastic_limit`` is set but not an
                integer >= 1.
        """
        if limits.max_iter is not None:
            integer_param("max_iter", limits.max_iter)
        if limits.elastic_limit is not None:
            integer_param("elastic_limit", limits.elastic_limit)
        return self._solve(problem, w0, limits)

    def _solve(
        self, problem: WaypointProblem, w0: np.ndarray, limits: SolveLimits
    ) -> WaypointSolution:
        n = problem.n
        if n == 0:
            return WaypointSolution(True, np.zeros(0), 0.0, problem.violation(np.zeros(0)))
        w = start = _start(problem, w0)
        info: dict[str, Any] = {"qp": self.qp, "hessian": self.hessian}
        iterations = 0
        try:
            w, iterations, info = self._run(problem, w, info, limits)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            log.debug("SQP failed: %s", exc)
            info["status"] = "error"
            info["error"] = str(exc)
        if not np.all(np.isfinite(w)):
            w = start
        try:
            obj, viol = float(problem.objective(w)), float(problem.violation(w))
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            log.debug("cannot evaluate the waypoint problem: %s", exc)
            obj, viol = float("nan"), float("inf")
        return WaypointSolution(
            success=bool(np.isfinite(obj) and viol <= self.feas_tol),
            w=w,
            objective=obj,
            violation=viol,
            iterations=iterations,
            info=info,
            finished=info.get("status") != "deadline",
        )

    def _run(
        self,
        problem: WaypointProblem,
        w: np.ndarray,
        info: dict[str, Any],
        limits: SolveLimits = _NO_LIMITS,
    ) -> tuple[np.ndarray, int, dict[str, Any]]:
        """The SQP loop; returns the last iterate, the iterations and the info dict.

        With a ``limits.deadline`` (a ``time.thread_time()`` value [s]) it stops with status
        ``"deadline"`` before any iteration after the first that would start past it; see
        :meth:`solve_within` for the other limits.
        """
        deadline = limits.deadline
        max_iter = self.max_iter
        if limits.max_iter is not None:
            max_iter = min(max_iter, int(limits.max_iter))
        elastic_limit = None if limits.elastic_limit is None else int(limits.elastic_limit)
        model = _Model(problem, w)
        n = problem.n
        lo, hi = problem.lower, problem.upper
        cur = _Iterate(w, problem.objective(w), problem.gradient(w), model.g0, model.j0)
        structured = self.hessian == "structured"
        part = _Partition(model) if self.hessian == "partitioned" else None
        v_cur = model.nl0  # the nonlinear terms' d phi / d z at cur.w (partitioned)
        if part is not None:
            curv = np.zeros((0, 0))
        else:
            curv = _CURV_INIT * np.eye(n) if structured else np.eye(n)
        nu = 1.0
        qp_solves = elastic_steps = 0
        elastic_mode = False
        elastic_run = 0
        stalled_slack = np.inf
        status = "max_iter"
        iterations = 0
        while iterations < max_iter:
            if iterations and deadline is not None and time.thread_time() >= deadline:
                status = "deadline"
                break
            iterations += 1
            b: _Sym | _SparseSym
            if part is not None:
                b = part.hessian(cur.w)
            else:
                b = _Sym(model.plus_objective_hessian(cur.w, curv) if structured else curv)
            dlo = np.maximum(lo - cur.w, -_MAX_STEP)
            dhi = np.minimum(hi - cur.w, _MAX_STEP)
            if not elastic_mode:
                res = self._qp.solve(b, cur.grad, cur.jac_qp(), -cur.g, dlo, dhi)
                qp_solves += 1
                if res.status != "solved":
                    elastic_mode = True
                    nu = max(nu, _NU_ELASTIC * (1.0 + float(np.max(np.abs(cur.grad)))))
            slack = 0.0
            if elastic_mode:
                res = self._elastic(b, cur, nu, dlo, dhi)
                qp_solves += 1
                elastic_steps += 1
                if res.status != "solved":
                    status = "qp_failed"
                    break
                slack = float(np.max(res.x[n:], initial=0.0))
                elastic_mode = slack > _SLACK_TOL
            elastic_run = elastic_run + 1 if elastic_mode else 0
            limited = elastic_limit is not None and elastic_run >= elastic_limit
            d, lam = res.x[:n], res.lam
            lam_max = float(np.max(lam, initial=0.0))
            if nu < 1.1 * lam_max:
                nu = 1.5 * lam_max
            viol1 = float(np.sum(np.maximum(cur.g, 0.0)))
            phi = cur.f + nu * viol1
            dphi = float(cur.grad @ d) + nu * (
                float(np.sum(np.maximum(cur.g + cur.jac @ d, 0.0))) - viol1
            )
            small = float(np.max(np.abs(d), initial=0.0)) <= self.tol or (
                -dphi <= 1e-3 * self.tol * (1.0 + abs(phi))
            )
            if small:
                if slack <= _SLACK_TOL or viol1 <= 0.0:
                    status = "converged"
                    break
                if (
                    limited
                    or nu >= _NU_MAX
                    or (self.stall_exit and slack >= _STALL * stalled_slack)
                ):
                    status = "infeasible"
                    break
                stalled_slack = slack
                nu *= 100.0
                continue
            if limited:
                status = "infeasible"
                break
            trial = self._line_search(
                problem, model, cur, b, d, (phi, dphi, nu), (dlo, dhi, slack > 0.0)
            )
            if trial is None:
                status = "line_search"
                break
            wt, ft, full = trial
            if part is not None:
                gt, jt, vt = model.evaluate(wt)
                new = _Iterate(wt, ft, problem.gradient(wt), gt, jt)
                part.update(new.w - cur.w, lam, v_cur, vt)
                v_cur = vt
            else:
                gt, jt = model.rows_and_jacobian(wt)
                new = _Iterate(wt, ft, problem.gradient(wt), gt, jt)
                curv = self._update(curv, cur, new, lam, structured)
            cur = new
            capped = bool(np.max(np.abs(d), initial=0.0) >= 0.999 * _MAX_STEP)
            if (
                full
                and not capped
                and slack <= _SLACK_TOL
                and self._kkt(cur, lam, res.mu[:n]) <= self.tol
            ):
                status = "converged"
                break
        info.update(status=status, qp_solves=qp_solves, elastic_steps=elastic_steps, penalty=nu)
        return cur.w, iterations, info

    @staticmethod
    def _kkt(cur: _Iterate, lam: np.ndarray, mu: np.ndarray) -> float:
        """Max KKT residual at ``cur`` with the multipliers of the last QP.

        ``max(|grad f + J' lam + mu|_inf, max(g, 0), max |lam_i g_i|)``, used after a full
        step (which keeps the bounds active in the QP active at ``cur``).
        """
        stat = cur.grad + cur.jac.T @ lam + mu
        primal = float(np.max(cur.g, initial=0.0))
        compl = float(np.max(np.abs(lam * cur.g), initial=0.0))
        return max(float(np.max(np.abs(stat), initial=0.0)), primal, compl)

    def _elastic(
        self, b: _Sym | _SparseSym, cur: _Iterate, nu: float, dlo: np.ndarray, dhi: np.ndarray
    ) -> _QpResult:
        """The elastic QP in ``(d, t)`` with step bounds ``dlo <= d <= dhi``; ``x = (d, t)``.

        Its Hessian is ``blkdiag(B, 0)`` and its rows ``[J, -I]``, built sparse from ``J``.
        """
        n, m = len(cur.w), len(cur.g)
        c = np.concatenate([cur.grad, np.full(m, nu)])
        jq = cur.jac_qp()
        g = sp.csc_matrix(
            (
                np.concatenate([jq.data, np.full(m, -1.0)]),
                np.concatenate([jq.indices, np.arange(m, dtype=jq.indices.dtype)]),
                np.concatenate(
                    [jq.indptr, jq.indptr[-1] + np.arange(1, m + 1, dtype=jq.indptr.dtype)]
                ),
            ),
            shape=(m, n + m),
        )
        xlo = np.concatenate([dlo, np.zeros(m)])
        xhi = np.concatenate([dhi, np.full(m, np.inf)])
        return self._qp.solve(b, c, g, -cur.g, xlo, xhi)

    def _line_search(
        self,
        problem: WaypointProblem,
        model: _Model,
        cur: _Iterate,
        b: _Sym | _SparseSym,
        d: np.ndarray,
        merit_data: tuple[float, float, float],
        step_data: tuple[np.ndarray, np.ndarray, bool],
    ) -> tuple[np.ndarray, float, bool] | None:
        """Armijo backtracking on ``phi``; one second-order correction of a rejected full step.

        Args:
            problem: The problem.
            model: Its row evaluator.
            cur: The current iterate.
            b: The Hessian model of this iteration.
            d: The QP step.
            merit_data: ``(phi(w), Dphi(w; d), nu)``.
            step_data: ``(dlo, dhi, elastic)``: the QP's step bounds and whether ``d`` came
                from the elastic QP with a nonzero slack (no correction then).

        Returns:
            The accepted point, ``f`` there and whether it is the full step ``w + d``, or
            ``None`` when no step length is accepted.
        """
        phi, dphi, nu = merit_data
        dlo, dhi, elastic = step_data
        lo, hi = problem.lower, problem.upper

        def merit(wt: np.ndarray) -> tuple[float, float, np.ndarray]:
            ft = float(problem.objective(wt))
            gt = model.rows(wt)
            val = ft + nu * float(np.sum(np.maximum(gt, 0.0)))
            return (val if np.isfinite(val) else np.inf), ft, gt

        wt = np.clip(cur.w + d, lo, hi)
        val, ft, gt = merit(wt)
        if val <= phi + _ARMIJO * dphi:
            return wt, ft, True
        if not elastic and np.all(np.isfinite(gt)):
            soc = self._qp.solve(b, cur.grad, cur.jac_qp(), -(gt - cur.jac @ d), dlo, dhi)
            if soc.status == "solved":
                ws = np.clip(cur.w + soc.x, lo, hi)
                val_soc, ft, _ = merit(ws)
                if val_soc <= phi + _ARMIJO * dphi:
                    return ws, ft, False
        alpha, val_alpha = 1.0, val
        while True:
            # minimiser of the quadratic through phi(0), Dphi and phi(alpha), kept in
            # [alpha / 4, alpha / 2]
            curve = val_alpha - phi - dphi * alpha
            guess = -dphi * alpha**2 / (2.0 * curve) if np.isfinite(curve) and curve > 0 else 0.0
            alpha = float(np.clip(guess, 0.25 * alpha, 0.5 * alpha))
            if alpha < _MIN_ALPHA:
                return None
            wt = np.clip(cur.w + alpha * d, lo, hi)
            val_alpha, ft, _ = merit(wt)
            if val_alpha <= phi + _ARMIJO * alpha * dphi:
                return wt, ft, False

    @staticmethod
    def _update(
        curv: np.ndarray, cur: _Iterate, new: _Iterate, lam: np.ndarray, structured: bool
    ) -> np.ndarray:
        """BFGS update of the curvature model from the step ``cur -> new``."""
        s = new.w - cur.w
        jd = new.jac
        y = (
            sp.csr_matrix(
                (jd.data - cur.jac.data, jd.indices, jd.indptr), shape=jd.shape, copy=False
            ).T
            @ lam
        )
        if not structured:
            y = y + new.grad - cur.grad
        bs = curv @ s
        sbs = float(s @ bs)
        if sbs <= 1e-16:
            return curv
        sy = float(s @ y)
        if structured:
            if sy <= 1e-8 * float(np.linalg.norm(s) * np.linalg.norm(y)) or sy <= 0.0:
                return curv
        elif sy < 0.2 * sbs:
            theta = 0.8 * sbs / (sbs - sy)
            y = theta * y + (1.0 - theta) * bs
            sy = float(s @ y)
        return curv + np.outer(y, y) / sy - np.outer(bs, bs) / sbs

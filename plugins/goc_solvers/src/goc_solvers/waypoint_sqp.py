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

The Hessian model ``B_k`` is positive definite. The default (``hessian="structured"``) is::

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

Rows of the constraints whose class declares ``affine = True`` (among the primitives
``grasp``, ``at``, ``above``, ``height``, ``tilt``) are evaluated once per problem and then as
``A w + b``; the other rows call their constraint.

The iteration stops (``"converged"``) when ``|d|_inf <= tol``, when the predicted merit
decrease ``-Dphi(w_k; d) <= 1e-3 tol (1 + |phi(w_k)|)``, or when after a full step the KKT
residual with the QP's multipliers (stationarity, feasibility, complementarity) is below
``tol``. Whatever the reason it stopped, ``success`` is ``problem.violation(w) <= feas_tol``.
QPs with more than 48 variables use PIQP's sparse solver, smaller ones its dense solver.
"""

from __future__ import annotations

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
from goc_framework.planning.slots import WaypointSolution, WaypointSolver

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
_DENSE_MAX_VARS = 48
"""QPs with more variables use PIQP's sparse solver (the elastic QP has ``n + m``)."""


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


class _PiqpQp:
    """``min 1/2 x'Px + c'x  s.t.  G x <= h,  lo <= x <= hi`` with PIQP.

    The dense solver for small QPs, the sparse one above ``_DENSE_MAX_VARS`` variables.
    """

    name = "piqp"

    def solve(
        self,
        p: np.ndarray,
        c: np.ndarray,
        g: np.ndarray,
        h: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
    ) -> _QpResult:
        """Solve the QP; ``lam`` are the multipliers of the rows of ``G``."""
        k = g.shape[0]
        solver: Any
        if len(c) <= _DENSE_MAX_VARS:
            solver = piqp.DenseSolver()
            pm: Any = np.asfortranarray(p)
            gm: Any = np.asfortranarray(g) if k else None
        else:
            solver = piqp.SparseSolver()
            pm = sp.csc_matrix(np.triu(p))
            gm = sp.csc_matrix(g) if k else None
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
        return _QpResult(state, np.zeros(len(c)), lam, mu)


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
        p: np.ndarray,
        c: np.ndarray,
        g: np.ndarray,
        h: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
    ) -> _QpResult:
        """Solve the QP; ``lam`` are the multipliers of the rows of ``G``."""
        n, k = len(c), g.shape[0]
        eye = np.eye(n)
        up, dn = np.isfinite(hi), np.isfinite(lo)
        a = np.vstack([g, eye[up], -eye[dn]])
        b = np.concatenate([h, hi[up], -lo[dn]])
        if a.shape[0] == 0:
            try:
                return _QpResult("solved", np.linalg.solve(p, -c), np.zeros(0), np.zeros(n))
            except np.linalg.LinAlgError:
                return _QpResult("failed", np.zeros(n), np.zeros(0), np.zeros(n))
        solver = clarabel.DefaultSolver(
            sp.csc_matrix(np.triu(p)),
            c,
            sp.csc_matrix(a),
            b,
            [clarabel.NonnegativeConeT(a.shape[0])],
            self.settings,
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
    """Fast evaluation of one problem's rows and its objective's Hessian.

    The constraint rows keep the order of :meth:`WaypointProblem.constraints`. Affine rows
    are stored as ``A w + b`` after one evaluation; the others call their constraint.
    """

    def __init__(self, problem: WaypointProblem, w: np.ndarray) -> None:
        self.problem = problem
        n = problem.n
        blocks: list[tuple[np.ndarray, np.ndarray]] = []
        self.nonlinear: list[tuple[Any, int, int, list[tuple[int, int, int, int]]]] = []
        row = 0
        for term in problem.terms:
            z = term.z(w)
            val = np.atleast_1d(np.asarray(term.constraint.value(z), dtype=float))
            jz = np.asarray(term.constraint.jacobian(z), dtype=float).reshape(len(val), -1)
            scatter = []
            col = 0
            for mp in term.maps:
                if mp.start >= 0:
                    scatter.append((col, col + mp.dim, mp.start, mp.start + mp.dim))
                col += mp.dim
            jw = np.zeros((len(val), n))
            for c0, c1, s0, s1 in scatter:
                jw[:, s0:s1] += jz[:, c0:c1]
            blocks.append((val, jw))
            if not is_affine(term.constraint):
                self.nonlinear.append((term, row, row + len(val), scatter))
            row += len(val)
        self.m = row
        self.g0 = np.concatenate([b[0] for b in blocks]) if blocks else np.zeros(0)
        self.j0 = np.vstack([b[1] for b in blocks]) if blocks else np.zeros((0, n))
        self.a_lin = self.j0.copy()
        self.nl_rows = np.zeros(self.m, dtype=bool)
        for _, r0, r1, _ in self.nonlinear:
            self.nl_rows[r0:r1] = True
            self.a_lin[r0:r1] = 0.0
        self.b_lin = np.where(self.nl_rows, 0.0, self.g0 - self.a_lin @ w)
        self._segments(problem)

    def _segments(self, problem: WaypointProblem) -> None:
        """Incidence ``E`` with ``E w - c`` = the stacked segment differences ``b - a``."""
        n = problem.n
        rows: list[tuple[int, int, np.ndarray]] = []
        for j, path in enumerate(problem.paths.paths):
            prev = -1
            for v in path:
                cur = problem.index[(j, v)]
                rows.append((prev, cur, problem.q0[j]))
                prev = cur
        k = len(rows)
        self.inc = np.zeros((D * k, n))
        self.seg_c = np.zeros(D * k)
        eye = np.eye(D)
        for i, (a, b, q0) in enumerate(rows):
            self.inc[D * i : D * i + D, b : b + D] += eye
            if a >= 0:
                self.inc[D * i : D * i + D, a : a + D] -= eye
            else:
                self.seg_c[D * i : D * i + D] = q0
        blk = np.arange(D * k).reshape(k, D)
        self.blk_r = np.repeat(blk, D, axis=1).ravel()
        self.blk_c = np.tile(blk, (1, D)).ravel()
        self.scale = np.asarray(problem.scale, dtype=float)
        self.delta = float(problem.delta)
        self.k = k

    def rows(self, w: np.ndarray) -> np.ndarray:
        """``g(w)``."""
        g = self.a_lin @ w + self.b_lin
        for term, r0, r1, _ in self.nonlinear:
            g[r0:r1] = term.constraint.value(term.z(w))
        return g

    def rows_and_jacobian(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(g(w), J(w))``."""
        g = self.a_lin @ w + self.b_lin
        jac = self.a_lin.copy()
        for term, r0, r1, scatter in self.nonlinear:
            z = term.z(w)
            g[r0:r1] = term.constraint.value(z)
            jz = np.asarray(term.constraint.jacobian(z), dtype=float).reshape(r1 - r0, -1)
            for c0, c1, s0, s1 in scatter:
                jac[r0:r1, s0:s1] += jz[:, c0:c1]
        return g, jac

    def objective_hessian(self, w: np.ndarray) -> np.ndarray:
        """``H_f(w) = E' blkdiag_s(S (I / r_s - e_s e_s' / r_s^3) S) E``."""
        if self.k == 0:
            return np.zeros((len(w), len(w)))
        blocks = cbar_hessian(
            (self.inc @ w - self.seg_c).reshape(self.k, D), self.scale, self.delta
        )
        hd = np.zeros((D * self.k, D * self.k))
        hd[self.blk_r, self.blk_c] = blocks.ravel()
        return self.inc.T @ hd @ self.inc


@dataclass
class _Iterate:
    """One SQP iterate: ``w`` with ``f``, ``grad f``, ``g`` and ``J`` there."""

    w: np.ndarray
    f: float
    grad: np.ndarray
    g: np.ndarray
    jac: np.ndarray


class SqpWaypointSolver(WaypointSolver):
    """Line-search SQP with an l1 merit function, warm-started from ``w0``.

    ``solution.info`` holds ``status`` (``"converged"``, ``"max_iter"``, ``"line_search"``,
    ``"infeasible"``, ``"qp_failed"``, ``"error"`` or, from :meth:`solve_until`,
    ``"deadline"``), ``qp``, ``hessian``, ``qp_solves``, ``elastic_steps`` and the final
    ``penalty`` ``nu``.

    Args:
        max_iter: SQP iteration limit (each solves one or two QPs, plus at most one
            second-order correction).
        tol: Stop when the step ``|d|_inf`` [m, rad] is below this, or the predicted merit
            decrease is below ``1e-3 * tol`` relative to the merit.
        feas_tol: Max violation accepted as feasible [m].
        qp: QP backend: ``"piqp"`` (PIQP's dense or sparse solver) or ``"clarabel"``.
        hessian: ``"structured"`` (exact objective Hessian plus a BFGS constraint-curvature
            estimate) or ``"bfgs"`` (damped BFGS of the whole Lagrangian Hessian).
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
        hessian: str = "structured",
        stall_exit: bool = True,
    ) -> None:
        self.max_iter = integer_param("max_iter", max_iter)
        self.tol = real_param("tol", tol, low=0.0, strict=True)
        self.feas_tol = real_param("feas_tol", feas_tol, low=0.0, strict=True)
        self.qp = choice_param("qp", qp, _QP_BACKENDS)
        self.hessian = choice_param("hessian", hessian, ("structured", "bfgs"))
        self.stall_exit = flag_param("stall_exit", stall_exit)
        self._qp = _QP_BACKENDS[qp]()

    def solve(self, problem: WaypointProblem, w0: np.ndarray) -> WaypointSolution:
        """Minimise ``f(w)`` s.t. ``g(w) <= 0`` and the bounds, from ``w0``."""
        return self._solve(problem, w0, None)

    def solve_until(
        self, problem: WaypointProblem, w0: np.ndarray, deadline: float
    ) -> WaypointSolution:
        """:meth:`solve`, stopped at a CPU-time deadline (status ``"deadline"``).

        It stops before any iteration after the first that would start with
        ``time.thread_time() >= deadline`` [s].
        """
        return self._solve(problem, w0, deadline)

    def _solve(
        self, problem: WaypointProblem, w0: np.ndarray, deadline: float | None
    ) -> WaypointSolution:
        n = problem.n
        if n == 0:
            return WaypointSolution(True, np.zeros(0), 0.0, problem.violation(np.zeros(0)))
        w = start = _start(problem, w0)
        info: dict[str, Any] = {"qp": self.qp, "hessian": self.hessian}
        iterations = 0
        try:
            w, iterations, info = self._run(problem, w, info, deadline)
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
        deadline: float | None = None,
    ) -> tuple[np.ndarray, int, dict[str, Any]]:
        """The SQP loop; returns the last iterate, the iterations and the info dict.

        With a ``deadline`` (a ``time.thread_time()`` value [s]) it stops with status
        ``"deadline"`` before any iteration after the first that would start past it.
        """
        model = _Model(problem, w)
        n = problem.n
        lo, hi = problem.lower, problem.upper
        cur = _Iterate(w, problem.objective(w), problem.gradient(w), model.g0, model.j0)
        structured = self.hessian == "structured"
        curv = _CURV_INIT * np.eye(n) if structured else np.eye(n)
        nu = 1.0
        qp_solves = elastic_steps = 0
        elastic_mode = False
        stalled_slack = np.inf
        status = "max_iter"
        iterations = 0
        while iterations < self.max_iter:
            if iterations and deadline is not None and time.thread_time() >= deadline:
                status = "deadline"
                break
            iterations += 1
            b = model.objective_hessian(cur.w) + curv if structured else curv
            dlo = np.maximum(lo - cur.w, -_MAX_STEP)
            dhi = np.minimum(hi - cur.w, _MAX_STEP)
            if not elastic_mode:
                res = self._qp.solve(b, cur.grad, cur.jac, -cur.g, dlo, dhi)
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
                if nu >= _NU_MAX or (self.stall_exit and slack >= _STALL * stalled_slack):
                    status = "infeasible"
                    break
                stalled_slack = slack
                nu *= 100.0
                continue
            trial = self._line_search(
                problem, model, cur, b, d, (phi, dphi, nu), (dlo, dhi, slack > 0.0)
            )
            if trial is None:
                status = "line_search"
                break
            wt, ft, full = trial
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
        self, b: np.ndarray, cur: _Iterate, nu: float, dlo: np.ndarray, dhi: np.ndarray
    ) -> _QpResult:
        """The elastic QP in ``(d, t)`` with step bounds ``dlo <= d <= dhi``; ``x = (d, t)``."""
        n, m = len(cur.w), len(cur.g)
        p = np.zeros((n + m, n + m))
        p[:n, :n] = b
        c = np.concatenate([cur.grad, np.full(m, nu)])
        g = np.hstack([cur.jac, -np.eye(m)])
        xlo = np.concatenate([dlo, np.zeros(m)])
        xhi = np.concatenate([dhi, np.full(m, np.inf)])
        return self._qp.solve(p, c, g, -cur.g, xlo, xhi)

    def _line_search(
        self,
        problem: WaypointProblem,
        model: _Model,
        cur: _Iterate,
        b: np.ndarray,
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
            soc = self._qp.solve(b, cur.grad, cur.jac, -(gt - cur.jac @ d), dlo, dhi)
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
        y = (new.jac - cur.jac).T @ lam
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

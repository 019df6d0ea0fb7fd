"""Timing slot backend: an SQP on the joint variables ``(tau, V)`` with cvxpy QPs.

The objective ``J(tau, V) = sum tau + sum_segments c(tau, V)`` (see
:mod:`goc_framework.planning.problems.timing`) is minimised over the stacked taus and the *free*
knot velocities (the start, stop and end velocities are constants) subject to the linear
rows ``A_le tau <= -gap``, ``A_eq tau = 0`` and the tau bounds. Every iteration solves the
QP

``min_d  g'd + 1/2 d'H d   s.t.  the constraints at tau + d_tau,  d_tau in a trust box``

with the exact gradient ``g`` and the exact Hessian ``H`` of ``J``, convexified only where
needed: ``H_VV`` is positive definite (the cost is a strictly convex quadratic in ``V`` for
fixed ``tau``), so ``H`` is positive definite iff the Schur complement
``S = H_tt - H_tV H_VV^{-1} H_Vt`` is; ``S`` is replaced by ``S+`` (eigenvalues made
positive, ``|lambda|`` floored), which leaves ``H`` unchanged whenever it already is
positive definite (an exact Newton-SQP step, quadratic convergence). The QP objective is
written as the DPP sum of squares

``1/2 |L d_tau|^2 + |p1 * (S_sum (d_V + K d_tau))|^2 + |p2 * (S_diff (d_V + K d_tau))|^2``

with ``L' L = S+``, ``K = H_VV^{-1} H_Vt`` and per-segment weights ``p1 = sqrt(3 w / tau)``,
``p2 = sqrt(w / tau)`` (``S_sum``/``S_diff`` are constant 0/+-1 selections of the two
knot velocities of each segment), so the cvxpy problem is built once per structure and only
its Parameters change. The trust box keeps ``tau + d_tau`` within ``[tau / 4, 4 tau]``; an
Armijo backtracking search on ``J`` globalises the step (every iterate is feasible, so
``J`` is the merit function).

The start (``problem.tau_init`` when well shaped, else the per-segment heuristic
:func:`~goc_solvers._timing_common.cold_guesses`, with a second start in the other basin of
a first segment whose one-segment cost has two) is projected onto the feasible polyhedron
by a second cvxpy problem, which also detects infeasibility. At convergence the active rows
are made exact by a least-squares projection and the velocities are set to their exact
minimiser for the final taus.
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from goc_framework.errors import choices
from goc_framework.interfaces.options import ParameterError, integer_param, real_param
from goc_framework.planning.problems.timing import (
    TimingModel,
    TimingProblem,
    constraint_matrices,
    segment_mixed_derivatives,
    segment_tau_derivatives,
    unstack_taus,
)
from goc_framework.planning.slots import TimingSolution, TimingSolver
from goc_solvers._cvxpy import import_cvxpy
from goc_solvers._timing_common import (
    cold_guesses,
    empty_solution,
    fallback_solution,
    joint_value,
    warm_guess,
)

__all__ = ["MISSING_CVXPY", "SqpTimingSolver"]

logger = logging.getLogger(__name__)

MISSING_CVXPY = "timing solver 'sqp' needs cvxpy: pip install 'goc-solvers[cvxpy]'"
"""The :class:`~goc_framework.errors.PluginError` message when cvxpy is not installed."""

_EPS = float(np.finfo(float).eps)
_TRUST_SHRINK = 0.25
"""A step keeps every tau above this fraction of its current value."""
_TRUST_GROW = 4.0
"""A step keeps every tau below this multiple of its current value."""
_SHORTEN_PENALTY = 100.0
"""Relative weight of shortening (versus lengthening) a tau when projecting a start."""


@dataclass
class _Layout:
    """Index bookkeeping of one structure (free velocity nodes, constraint rows).

    Attributes:
        n: Number of stacked taus.
        axes: Axes with a positive weight (the only ones whose velocities matter).
        free_nodes: Node-chain indices of the free velocities.
        left_free: Per segment, the free index of its start node or ``-1``.
        right_free: Per segment, the free index of its end node or ``-1``.
        a_le: le rows ``(n_le, n)`` on the stacked taus.
        eq_basis: Orthonormal basis ``(r, n)`` of the row space of the eq rows.
    """

    n: int
    axes: np.ndarray
    free_nodes: np.ndarray
    left_free: np.ndarray
    right_free: np.ndarray
    a_le: np.ndarray
    eq_basis: np.ndarray

    @property
    def n_free(self) -> int:
        """Number of free velocity nodes."""
        return int(self.free_nodes.size)

    @property
    def n_vel(self) -> int:
        """Number of velocity unknowns of the QP (free nodes times weighted axes)."""
        return self.n_free * int(self.axes.size)


@dataclass
class _Structure:
    """The cvxpy problems (QP step and feasibility projection) of one structure.

    Attributes:
        layout: The index bookkeeping.
        qp: The step QP.
        qp_params: Its Parameters by name.
        d_tau: The tau step Variable.
        d_vel: The velocity step Variable (``None`` without free velocities).
        proj: The projection onto the feasible polyhedron.
        proj_params: Its Parameters by name.
        proj_tau: The projected taus Variable.
        selection_sum: ``S_sum`` ``(n, n_free)``: per segment, the sum of its free end
            velocities.
        selection_diff: ``S_diff`` ``(n, n_free)``: end minus start velocity (free ends).
    """

    layout: _Layout
    qp: Any
    qp_params: dict[str, Any]
    d_tau: Any
    d_vel: Any
    proj: Any
    proj_params: dict[str, Any]
    proj_tau: Any
    selection_sum: sp.csr_matrix
    selection_diff: sp.csr_matrix


def _layout(problem: TimingProblem, model: TimingModel) -> _Layout:
    """The index bookkeeping of ``problem``."""
    a_le, _, a_eq, _ = constraint_matrices(problem)
    if a_eq.shape[0]:
        _, sing, vt = np.linalg.svd(a_eq, full_matrices=False)
        rank = int(np.sum(sing > 1e-10 * max(1.0, float(sing[0]))))
        eq_basis = vt[:rank].copy()
    else:
        eq_basis = np.zeros((0, model.n))
    free_nodes = np.flatnonzero(model.free)
    index = np.full(model.n_nodes, -1, dtype=int)
    index[free_nodes] = np.arange(free_nodes.size)
    return _Layout(
        n=model.n,
        axes=np.flatnonzero(model.weights > 0.0),
        free_nodes=free_nodes,
        left_free=index[model.left],
        right_free=index[model.right],
        a_le=a_le,
        eq_basis=eq_basis,
    )


def _selections(layout: _Layout) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """``S_sum`` and ``S_diff`` ``(n, n_free)``: sum / difference of a segment's free ends."""
    seg = np.arange(layout.n)
    has_l = layout.left_free >= 0
    has_r = layout.right_free >= 0
    rows = np.concatenate([seg[has_l], seg[has_r]])
    cols = np.concatenate([layout.left_free[has_l], layout.right_free[has_r]])
    shape = (layout.n, layout.n_free)
    ones = np.ones(rows.size)
    sign = np.concatenate([-np.ones(int(has_l.sum())), np.ones(int(has_r.sum()))])
    return (
        sp.csr_matrix((ones, (rows, cols)), shape=shape),
        sp.csr_matrix((sign, (rows, cols)), shape=shape),
    )


def _build_structure(cp: Any, layout: _Layout) -> _Structure:
    """Build the DPP step QP and the projection problem of ``layout``."""
    n, n_axes = layout.n, int(layout.axes.size)
    n_le, n_eq = layout.a_le.shape[0], layout.eq_basis.shape[0]
    d_tau = cp.Variable(n, name="d_tau")
    params: dict[str, Any] = {
        "L": cp.Parameter((n, n), name="L"),
        "g_tau": cp.Parameter(n, name="g_tau"),
        "lb": cp.Parameter(n, name="lb"),
        "ub": cp.Parameter(n, name="ub"),
    }
    objective = 0.5 * cp.sum_squares(params["L"] @ d_tau) + params["g_tau"] @ d_tau
    s_sum, s_diff = _selections(layout)
    d_vel = None
    if layout.n_vel:
        d_vel = cp.Variable(layout.n_vel, name="d_vel")
        eye = sp.identity(n_axes, format="csr")
        big_sum = sp.kron(eye, s_sum, format="csr")
        big_diff = sp.kron(eye, s_diff, format="csr")
        m = n * n_axes
        params.update(
            p1=cp.Parameter(m, name="p1", nonneg=True),
            p2=cp.Parameter(m, name="p2", nonneg=True),
            m1=cp.Parameter((m, n), name="m1"),
            m2=cp.Parameter((m, n), name="m2"),
            g_vel=cp.Parameter(layout.n_vel, name="g_vel"),
        )
        u1 = cp.multiply(params["p1"], big_sum @ d_vel) + params["m1"] @ d_tau
        u2 = cp.multiply(params["p2"], big_diff @ d_vel) + params["m2"] @ d_tau
        objective = objective + cp.sum_squares(u1) + cp.sum_squares(u2)
        objective = objective + params["g_vel"] @ d_vel
    constraints = [d_tau >= params["lb"], d_tau <= params["ub"]]
    if n_le:
        params["b_le"] = cp.Parameter(n_le, name="b_le")
        constraints.append(layout.a_le @ d_tau <= params["b_le"])
    if n_eq:
        params["b_eq"] = cp.Parameter(n_eq, name="b_eq")
        constraints.append(layout.eq_basis @ d_tau == params["b_eq"])
    qp = cp.Problem(cp.Minimize(objective), constraints)
    # Projection of a guess onto the feasible polyhedron (feasible start, infeasibility).
    tau = cp.Variable(n, name="tau")
    proj_params: dict[str, Any] = {
        "scaled_target": cp.Parameter(n, name="scaled_target"),
        "scale": cp.Parameter(n, name="scale", nonneg=True),
        "lo": cp.Parameter(name="lo"),
        "hi": cp.Parameter(name="hi"),
    }
    proj_cons = [tau >= proj_params["lo"], tau <= proj_params["hi"]]
    if n_le:
        proj_params["b_le"] = cp.Parameter(n_le, name="b_le")
        proj_cons.append(layout.a_le @ tau <= proj_params["b_le"])
    if n_eq:
        proj_cons.append(layout.eq_basis @ tau == 0.0)
    # Shortening a segment costs like 1/tau^3, lengthening it only linearly: the shortfall
    # below the guess is penalised _SHORTEN_PENALTY times harder.
    residual = cp.multiply(proj_params["scale"], tau) - proj_params["scaled_target"]
    shortfall = cp.Variable(n, name="shortfall", nonneg=True)
    proj_cons.append(shortfall >= -residual)
    proj_objective = cp.sum_squares(residual) + _SHORTEN_PENALTY * cp.sum_squares(shortfall)
    proj = cp.Problem(cp.Minimize(proj_objective), proj_cons)
    if not (qp.is_dcp(dpp=True) and proj.is_dcp(dpp=True)):  # pragma: no cover - by design
        raise RuntimeError("timing SQP problems are not DPP")
    return _Structure(
        layout=layout,
        qp=qp,
        qp_params=params,
        d_tau=d_tau,
        d_vel=d_vel,
        proj=proj,
        proj_params=proj_params,
        proj_tau=tau,
        selection_sum=s_sum,
        selection_diff=s_diff,
    )


@dataclass
class _Local:
    """Objective, gradient and convexified QP data at one iterate.

    Attributes:
        value: ``J`` at the iterate.
        g_tau: ``dJ/dtau`` ``(n,)``.
        g_vel: ``dJ/dV`` of the QP's velocity unknowns, axis-major ``(n_vel,)``.
        factor: ``L`` with ``L' L = S+`` ``(n, n)``.
        k_mats: Per weighted axis ``K_k = H_VV,k^{-1} H_Vt,k`` ``(n_free, n)``.
        p1: ``sqrt(3 w / tau)`` per axis and segment, axis-major ``(n * axes,)``.
        p2: ``sqrt(w / tau)``, axis-major ``(n * axes,)``.
        convexified: Whether ``S`` had to be modified on the working null space.
    """

    value: float
    g_tau: np.ndarray
    g_vel: np.ndarray
    factor: np.ndarray
    k_mats: list[np.ndarray]
    p1: np.ndarray
    p2: np.ndarray
    convexified: bool


def _flipped(mat: np.ndarray) -> tuple[np.ndarray, bool]:
    """``mat`` with its eigenvalues replaced by ``max(|lambda|, floor)``; whether any changed.

    Args:
        mat: A symmetric matrix ``(k, k)``.

    Returns:
        ``(positive definite matrix, modified)``.
    """
    if mat.shape[0] == 0:
        return mat.copy(), False
    evals, evecs = np.linalg.eigh(mat)
    floor = 1e-9 * max(1.0, float(np.max(np.abs(evals))))
    fixed = np.maximum(np.abs(evals), floor)
    return (evecs * fixed) @ evecs.T, bool(np.any(evals < floor))


def _convexified_factor(s_mat: np.ndarray, work_rows: np.ndarray) -> tuple[np.ndarray, bool]:
    """A factor ``L`` (``L' L = S+``) of a positive definite modification ``S+`` of ``S``.

    With ``Z``/``Y`` orthonormal bases of the null/row space of the working rows (the
    equalities and the inequalities expected active), ``S`` is kept exactly on ``Z`` and in
    the coupling ``Z'SY`` whenever ``Z'SZ`` is positive definite (so the step along the free
    directions is an exact Newton step); only the Schur complement in the ``Y`` block, whose
    step the working rows pin, is made positive. An indefinite ``Z'SZ`` is flipped.

    Args:
        s_mat: The symmetric Schur complement ``S`` ``(n, n)``.
        work_rows: Working constraint rows ``(r, n)`` on the tau step.

    Returns:
        ``(L, modified)`` where ``modified`` says whether ``Z'SZ`` had to be changed.
    """
    n = s_mat.shape[0]
    if work_rows.shape[0]:
        _, sing, vt = np.linalg.svd(work_rows, full_matrices=True)
        rank = int(np.sum(sing > 1e-10 * max(1.0, float(sing[0]))))
    else:
        vt, rank = np.eye(n), 0
    basis = np.vstack([vt[rank:], vt[:rank]]).T  # [Z, Y]
    nz = n - rank
    s_rot = basis.T @ s_mat @ basis
    s_zz, s_zy, s_yy = s_rot[:nz, :nz], s_rot[:nz, nz:], s_rot[nz:, nz:]
    zz_plus, modified = _flipped(s_zz)
    coupling = s_zy.T @ np.linalg.solve(zz_plus, s_zy) if nz and rank else np.zeros_like(s_yy)
    schur_plus, _ = _flipped(s_yy - coupling)
    rot_plus = np.block([[zz_plus, s_zy], [s_zy.T, schur_plus + coupling]])
    plus = basis @ rot_plus @ basis.T
    evals, evecs = np.linalg.eigh(0.5 * (plus + plus.T))
    floor = 1e-12 * max(1.0, float(np.max(np.abs(evals), initial=0.0)))
    return np.sqrt(np.maximum(evals, floor))[:, None] * evecs.T, modified


def _local(
    model: TimingModel,
    layout: _Layout,
    tau: np.ndarray,
    vel: np.ndarray,
    work_rows: np.ndarray,
) -> _Local:
    """Exact derivatives of ``J`` at ``(tau, vel)`` and the convexified QP data.

    ``work_rows`` are the constraint rows expected active (see :func:`_convexified_factor`).

    Per segment (``a``/``b`` its start/end velocity, ``w`` the axis weights),
    ``c = sum_k w_k (12 dx^2 / tau^3 - 12 dx (a + b) / tau^2 + 4 (a^2 + a b + b^2) / tau)``;
    its ``tau`` and mixed derivatives are
    :func:`~goc_framework.planning.problems.timing.segment_tau_derivatives` and
    :func:`~goc_framework.planning.problems.timing.segment_mixed_derivatives`.
    """
    w = model.weights
    dx = model.dx
    va, vb = vel[model.left], vel[model.right]
    inv = 1.0 / tau
    inv2 = inv * inv
    big_b = np.sum(dx * (va + vb) * w, axis=1)
    big_q = (va * va + va * vb + vb * vb) @ w
    value = joint_value(model, tau, vel)
    g_tau, h_tt = segment_tau_derivatives(tau, model.length_sq, big_b, big_q)
    # Unweighted first and mixed derivatives per segment and axis.
    dx12 = 12.0 * dx * inv2[:, None]
    ga = -dx12 + (8.0 * va + 4.0 * vb) * inv[:, None]
    gb = -dx12 + (4.0 * va + 8.0 * vb) * inv[:, None]
    ca, cb = segment_mixed_derivatives(tau, dx, va, vb)
    n, n_free = layout.n, layout.n_free
    seg = np.arange(n)
    has_l = layout.left_free >= 0
    has_r = layout.right_free >= 0
    s_mat = np.diag(h_tt)
    k_mats: list[np.ndarray] = []
    g_vel_parts: list[np.ndarray] = []
    if layout.n_vel:
        # T: the unweighted tridiagonal H_VV of one axis over the free nodes (banded form).
        diag = np.zeros(n_free)
        np.add.at(diag, layout.left_free[has_l], 8.0 * inv[has_l])
        np.add.at(diag, layout.right_free[has_r], 8.0 * inv[has_r])
        upper = np.zeros(n_free)
        both = has_l & has_r
        # Free nodes are consecutive in the chain here, so right_free = left_free + 1.
        upper[layout.right_free[both]] = 4.0 * inv[both]
        banded = np.vstack([upper, diag])
        for k in layout.axes:
            c_hat = np.zeros((n_free, n))
            c_hat[layout.left_free[has_l], seg[has_l]] = ca[has_l, k]
            c_hat[layout.right_free[has_r], seg[has_r]] = cb[has_r, k]
            if n_free == 1:
                k_mat = c_hat / diag[0]
            else:
                k_mat = scipy.linalg.solveh_banded(banded, c_hat, check_finite=False)
            s_mat -= w[k] * (c_hat.T @ k_mat)
            k_mats.append(k_mat)
            g_k = np.zeros(n_free)
            np.add.at(g_k, layout.left_free[has_l], w[k] * ga[has_l, k])
            np.add.at(g_k, layout.right_free[has_r], w[k] * gb[has_r, k])
            g_vel_parts.append(g_k)
    factor, convexified = _convexified_factor(0.5 * (s_mat + s_mat.T), work_rows)
    w_axes = w[layout.axes]
    p1 = np.sqrt(3.0 * w_axes[:, None] * inv[None, :]).reshape(-1)
    p2 = np.sqrt(w_axes[:, None] * inv[None, :]).reshape(-1)
    return _Local(
        value=value,
        g_tau=g_tau,
        g_vel=np.concatenate([*g_vel_parts, np.zeros(0)]),
        factor=factor,
        k_mats=k_mats,
        p1=p1,
        p2=p2,
        convexified=convexified,
    )


class SqpTimingSolver(TimingSolver):
    """Timing backend: exact-Hessian SQP on ``(tau, V)``, QPs by cvxpy (DPP, re-solved).

    Attributes:
        solver: The cvxpy solver name of the QPs (e.g. ``"CLARABEL"``, ``"PIQP"``).
        max_iter: Maximum SQP iterations per start.
        tol: Convergence tolerance on the step (relative to the iterate's scale) [1].
        feas_tol: Tolerance on the constraint violation of the final point [s].
        max_line_search: Maximum backtracking halvings per step.
        solver_options: Extra keyword arguments for ``cvxpy.Problem.solve``.
    """

    name = "sqp"
    objective: ClassVar[str] = "paper"

    def __init__(
        self,
        solver: str = "CLARABEL",
        max_iter: int = 50,
        tol: float = 1e-7,
        feas_tol: float = 1e-7,
        max_line_search: int = 30,
        solver_options: dict[str, Any] | None = None,
    ) -> None:
        """Configure the solver.

        Args:
            solver: cvxpy solver for the QPs; must be installed.
            max_iter: Maximum SQP iterations per start.
            tol: Step tolerance: converged when ``|d|_inf <= tol * (1 + |z|_inf)`` [1].
            feas_tol: Largest constraint violation of an accepted solution [s].
            max_line_search: Maximum backtracking halvings per step.
            solver_options: Extra keyword arguments for ``cvxpy.Problem.solve``.

        Raises:
            PluginError: If cvxpy is not installed.
            ConfigError: If ``solver`` is not an installed cvxpy solver or a value is bad.
        """
        self._cp = import_cvxpy(MISSING_CVXPY)
        installed = self._cp.installed_solvers()
        if not isinstance(solver, str) or solver not in installed:
            raise ParameterError(
                "solver",
                f"={solver!r} is not an installed cvxpy solver; installed: {choices(installed)}",
            )
        if solver_options is not None and not isinstance(solver_options, dict):
            raise ParameterError("solver_options", f" must be a dictionary, got {solver_options!r}")
        self.solver = solver
        self.max_iter = integer_param("max_iter", max_iter)
        self.tol = real_param("tol", tol, low=0.0, strict=True)
        self.feas_tol = real_param("feas_tol", feas_tol, low=0.0, strict=True)
        self.max_line_search = integer_param("max_line_search", max_line_search)
        self.solver_options = dict(solver_options or {})
        self._structures: dict[tuple[Any, ...], _Structure] = {}

    # -- public ---------------------------------------------------------------------------

    def solve(self, problem: TimingProblem) -> TimingSolution:
        """Solve the timing problem (never raises on numerical trouble).

        Args:
            problem: The timing problem; ``problem.tau_init`` is the warm start when it
                has the right shapes and is finite.

        Returns:
            The solution; ``success=False`` with the best point found on failure.
        """
        started = time.perf_counter()
        best: dict[str, Any] = {}
        try:
            solution = self._solve(problem, best)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError, self._cp.SolverError) as exc:
            logger.warning("sqp timing solve failed: %s", exc)
            solution = self._fallback(problem, best, f"numerical failure: {exc}")
        solution.info["time_s"] = time.perf_counter() - started
        return solution

    # -- structure ------------------------------------------------------------------------

    def _structure(self, problem: TimingProblem) -> _Structure:
        """The cached cvxpy problems of ``problem``'s structure (and weighted axes)."""
        model = problem.model
        key = (problem.structure_key, tuple(np.flatnonzero(model.weights > 0.0).tolist()))
        struct = self._structures.get(key)
        if struct is None:
            if len(self._structures) >= 32:
                self._structures.clear()
            struct = _build_structure(self._cp, _layout(problem, model))
            self._structures[key] = struct
        return struct

    def _run(self, prob: Any) -> bool:
        """Solve a cvxpy problem; whether it returned a usable solution.

        cvxpy's "solution may be inaccurate" warning is logged (debug) instead: the SQP
        checks its own convergence and feasibility.
        """
        cp = self._cp
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            prob.solve(solver=self.solver, warm_start=True, **self.solver_options)
        if prob.status == cp.OPTIMAL_INACCURATE:
            logger.debug("cvxpy/%s returned an inaccurate solution", self.solver)
        return prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)

    # -- starts ---------------------------------------------------------------------------

    def _project(
        self, problem: TimingProblem, struct: _Structure, guess: np.ndarray
    ) -> np.ndarray | None:
        """A feasible point near ``guess``, or ``None`` when the constraints are infeasible.

        Minimises ``sum_i (tau_i - g_i)^2 / g_i`` (``g`` the clipped guess; ``2 / g_i`` is the
        curvature of a rest-to-rest segment at its optimum ``g_i``) with shortening penalised
        ``_SHORTEN_PENALTY`` times more than lengthening.
        """
        layout = struct.layout
        x = np.clip(guess, problem.tau_min, problem.tau_max)
        if self._violation(problem, layout, x) <= 1e-9 * max(1.0, problem.tau_max):
            return x
        params = struct.proj_params
        scale = 1.0 / np.sqrt(x)
        params["scale"].value = scale
        params["scaled_target"].value = scale * x
        params["lo"].value = problem.tau_min
        params["hi"].value = problem.tau_max
        if "b_le" in params:
            params["b_le"].value = np.full(layout.a_le.shape[0], -problem.gap)
        if not self._run(struct.proj):
            logger.info("timing problem is infeasible (projection status %s)", struct.proj.status)
            return None
        value = struct.proj_tau.value
        if value is None:
            return None
        return np.clip(np.asarray(value, dtype=float), problem.tau_min, problem.tau_max)

    # -- the solve ------------------------------------------------------------------------

    @staticmethod
    def _violation(problem: TimingProblem, layout: _Layout, x: np.ndarray) -> float:
        """Largest violation of the bounds and the le/eq rows at ``x``."""
        parts = [
            0.0,
            float(np.max(problem.tau_min - x, initial=0.0)),
            float(np.max(x - problem.tau_max, initial=0.0)),
            float(np.max(layout.a_le @ x + problem.gap, initial=0.0)),
            float(np.max(np.abs(layout.eq_basis @ x), initial=0.0)),
        ]
        return max(parts)

    def _fallback(
        self, problem: TimingProblem, best: dict[str, Any], reason: str
    ) -> TimingSolution:
        """A ``success=False`` solution at the best point recorded so far (taus ``> 0``)."""
        return fallback_solution(problem, best, reason, require_positive=True)

    def _solve(self, problem: TimingProblem, best: dict[str, Any]) -> TimingSolution:
        """The solve proper (may raise on numerical trouble; :meth:`solve` catches)."""
        model = problem.model
        if model.n == 0:
            return empty_solution(problem, {"warm": False, "qp_solves": 0})
        if not (np.all(np.isfinite(model.dx)) and np.all(np.isfinite(model.fixed_values))):
            logger.warning("timing problem has non-finite points or velocities")
            return self._fallback(problem, best, "non-finite input")
        struct = self._structure(problem)
        warm_x = warm_guess(problem)
        guesses = [warm_x] if warm_x is not None else cold_guesses(problem, model)
        best["x"] = np.clip(guesses[0], problem.tau_min, problem.tau_max)
        found: tuple[float, np.ndarray, dict[str, Any]] | None = None
        iterations = 0
        qp_solves = 0
        for guess in guesses:
            x = self._project(problem, struct, guess)
            qp_solves += 1
            if x is None:
                best["info"] = {"warm": warm_x is not None, "qp_solves": qp_solves}
                return self._fallback(problem, best, "infeasible constraints")
            if found is None:
                best["x"] = x
            x, its, converged, info = self._sqp(problem, model, struct, x)
            iterations += its
            qp_solves += its
            if not converged:
                if found is None:
                    best.update(x=x, iterations=iterations, info=info)
                continue
            x = self._polish(problem, struct.layout, x)
            violation = self._violation(problem, struct.layout, x)
            info["violation"] = violation
            if violation > self.feas_tol * max(1.0, float(np.max(x))):
                if found is None:
                    best.update(x=x, iterations=iterations, info=info)
                    best["info"]["reason"] = "infeasible final point"
                continue
            objective = model.objective(x)
            if np.isfinite(objective) and (found is None or objective < found[0]):
                found = (objective, x, info)
        if found is None:
            best["iterations"] = iterations
            reason = best.get("info", {}).get("reason", "failed")
            best.setdefault("info", {})["qp_solves"] = qp_solves
            return self._fallback(problem, best, reason)
        _, x, info = found
        vel = model.velocities(x)
        info.update(warm=warm_x is not None, starts=len(guesses), qp_solves=qp_solves)
        return TimingSolution(
            success=True,
            taus=unstack_taus(problem, x),
            velocities=model.split_velocities(vel),
            objective=joint_value(model, x, vel),
            iterations=iterations,
            info=info,
        )

    def _set_qp(
        self, problem: TimingProblem, struct: _Structure, tau: np.ndarray, local: _Local
    ) -> None:
        """Write the QP data of the iterate into the cvxpy Parameters."""
        layout = struct.layout
        params = struct.qp_params
        params["L"].value = local.factor
        params["g_tau"].value = local.g_tau
        params["lb"].value = np.maximum(problem.tau_min - tau, (_TRUST_SHRINK - 1.0) * tau)
        params["ub"].value = np.minimum(problem.tau_max - tau, (_TRUST_GROW - 1.0) * tau)
        if "b_le" in params:
            params["b_le"].value = -problem.gap - layout.a_le @ tau
        if "b_eq" in params:
            params["b_eq"].value = -(layout.eq_basis @ tau)
        if layout.n_vel:
            n = layout.n
            s_sum = struct.selection_sum
            s_diff = struct.selection_diff
            m1 = np.empty((n * layout.axes.size, n))
            m2 = np.empty_like(m1)
            for a, k_mat in enumerate(local.k_mats):
                m1[a * n : (a + 1) * n] = s_sum @ k_mat
                m2[a * n : (a + 1) * n] = s_diff @ k_mat
            params["p1"].value = local.p1
            params["p2"].value = local.p2
            params["m1"].value = local.p1[:, None] * m1
            params["m2"].value = local.p2[:, None] * m2
            params["g_vel"].value = local.g_vel

    def _sqp(
        self,
        problem: TimingProblem,
        model: TimingModel,
        struct: _Structure,
        x: np.ndarray,
    ) -> tuple[np.ndarray, int, bool, dict[str, Any]]:
        """SQP iterations from the feasible taus ``x`` (velocities start at their optimum).

        Returns:
            ``(x, iterations, converged, info)``.
        """
        layout = struct.layout
        vel = model.velocities(x)
        free, axes = layout.free_nodes, layout.axes
        reason = "max_iter reached"
        converged = False
        iterations = 0
        step_norm = float("inf")
        convexified = 0
        local = _local(model, layout, x, vel, self._work_rows(problem, layout, x))
        while iterations < self.max_iter:
            iterations += 1
            convexified += int(local.convexified)
            self._set_qp(problem, struct, x, local)
            if not self._run(struct.qp):
                reason = f"QP status {struct.qp.status}"
                break
            d_tau = np.asarray(struct.d_tau.value, dtype=float)
            d_vel = np.zeros((free.size, axes.size))
            if struct.d_vel is not None:
                d_vel = np.asarray(struct.d_vel.value, dtype=float).reshape(axes.size, -1).T
            cur_v = vel[np.ix_(free, axes)]
            scale_t = 1.0 + float(np.max(np.abs(x)))
            scale_v = 1.0 + float(np.max(np.abs(cur_v), initial=0.0))
            step_norm = max(
                float(np.max(np.abs(d_tau))) / scale_t,
                float(np.max(np.abs(d_vel), initial=0.0)) / scale_v,
            )
            if step_norm <= self.tol:
                converged = True
                reason = "converged"
                break
            slope = float(local.g_tau @ d_tau)
            if struct.d_vel is not None:
                slope += float(local.g_vel @ np.asarray(struct.d_vel.value, dtype=float))
            alpha = 1.0
            accepted = False
            f_tol = 10.0 * _EPS * abs(local.value)
            trial_v = vel.copy()
            for _ in range(self.max_line_search):
                x_new = x + alpha * d_tau
                trial_v[np.ix_(free, axes)] = cur_v + alpha * d_vel
                f_new = joint_value(model, x_new, trial_v)
                if np.isfinite(f_new) and f_new <= local.value + 1e-4 * alpha * min(slope, 0.0) + (
                    f_tol
                ):
                    accepted = True
                    break
                alpha *= 0.5
            if not accepted:
                if step_norm <= 1e3 * self.tol:
                    converged = True
                    reason = "converged (no further decrease)"
                else:
                    reason = "line search failed"
                break
            # The working set predicted by the full QP step drives the next convexification.
            work = self._work_rows(problem, layout, x + d_tau)
            x = np.clip(x_new, problem.tau_min, problem.tau_max)
            vel = trial_v.copy()
            local = _local(model, layout, x, vel, work)
        info = {
            "reason": reason,
            "step": step_norm,
            "convexified": convexified,
        }
        return x, iterations, converged, info

    @staticmethod
    def _active(
        problem: TimingProblem, layout: _Layout, x: np.ndarray, rel_tol: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Masks of the (nearly) active le rows, lower and upper bounds at ``x``."""
        tol = rel_tol * (1.0 + float(np.max(np.abs(x), initial=0.0)))
        at_lo = x - problem.tau_min <= tol
        at_hi = (problem.tau_max - x <= tol) & ~at_lo
        le_active = layout.a_le @ x + problem.gap >= -tol
        return le_active, at_lo, at_hi

    def _work_rows(self, problem: TimingProblem, layout: _Layout, x: np.ndarray) -> np.ndarray:
        """Rows of the equalities and of the inequalities (nearly) active at ``x``."""
        le_active, at_lo, at_hi = self._active(problem, layout, x, 1e-6)
        eye = np.eye(layout.n)
        return np.vstack([layout.eq_basis, layout.a_le[le_active], eye[at_lo | at_hi]])

    def _polish(self, problem: TimingProblem, layout: _Layout, x: np.ndarray) -> np.ndarray:
        """Make the (nearly) active rows exact by a least-squares correction of ``x``."""
        lo, hi = problem.tau_min, problem.tau_max
        le_active, at_lo, at_hi = self._active(problem, layout, x, 1e-7)
        eye = np.eye(layout.n)
        rows = np.vstack([layout.eq_basis, layout.a_le[le_active], eye[at_lo], eye[at_hi]])
        target = np.concatenate(
            [
                np.zeros(layout.eq_basis.shape[0]),
                np.full(int(le_active.sum()), -problem.gap),
                np.full(int(at_lo.sum()), lo),
                np.full(int(at_hi.sum()), hi),
            ]
        )
        if rows.shape[0] == 0:
            return x
        correction, *_ = np.linalg.lstsq(rows, rows @ x - target, rcond=None)
        polished = x - correction
        polished[at_lo] = lo
        polished[at_hi] = hi
        if self._violation(problem, layout, polished) <= self._violation(problem, layout, x):
            return np.clip(polished, lo, hi)
        return x

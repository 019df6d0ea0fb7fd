"""Horizon slot backend: cvxpy with Parameters (DPP), built once and re-solved every cycle.

The neutral form ``min 1/2 w'Pw + q'w  s.t.  l <= Cw <= u`` of
:mod:`goc_framework.planning.problems.horizon` is written once per layout as the cvxpy problem

    ``min  1/2 quad_form(w, P) + q' w``
    ``s.t. A_eq w == b_eq,  A_in w <= b_in``

over the rows whose bounds are finite: ``C[eq] w == l[eq]`` (the structure's equality
rows), ``C[up] w <= u[up]`` and ``-C[lo] w <= -l[lo]``. ``q``, ``b`` and the data of every
stored entry of ``A`` (velocity and acceleration rows scale with ``1/dt``, separation rows
carry the normals) are cvxpy Parameters: ``A w`` is the DPP expression
``scatter @ multiply(a, gather @ w)`` with constant 0/1 matrices ``gather`` (picks the
variable of each stored entry) and ``scatter`` (sums the entries into their rows). ``P`` is
a constant of the problem: it changes only with ``dt`` or the weights, and then the problem
is rebuilt, as it is when the structure key or the finiteness pattern of the bounds
changes. Otherwise a cycle only sets parameter values and calls ``Problem.solve``, which
reuses cvxpy's cached canonicalisation.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from goc_framework.errors import choices
from goc_framework.interfaces.options import ParameterError, flag_param
from goc_framework.planning.problems.horizon import (
    HorizonQPStructure,
    HorizonQPValues,
    RowSelection,
)
from goc_solvers._cvxpy import import_cvxpy
from goc_solvers.horizon_base import (
    CachedHorizonSolver,
    NativeOutcome,
    SignedRowLayout,
)

logger = logging.getLogger(__name__)

MISSING_CVXPY = "horizon solver 'cvxpy' needs cvxpy: pip install 'goc-solvers[cvxpy]'"
"""The :class:`~goc_framework.errors.PluginError` message when cvxpy is not installed."""
RESERVED_OPTIONS = ("solver", "warm_start", "verbose", "ignore_dpp", "enforce_dpp", "gp", "qcp")
"""``Problem.solve`` arguments that ``solver_options`` may not override."""


def _gather_scatter(selection: RowSelection) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """0/1 matrices with ``selection`` times ``w`` = ``scatter @ (data * (gather @ w))``.

    Args:
        selection: A CSC pattern with ``nnz`` stored entries.

    Returns:
        ``(gather, scatter)``: ``(nnz, n)`` picking each entry's column of ``w`` and
        ``(r, nnz)`` summing each entry into its row.
    """
    rows, n = selection.shape
    nnz = selection.indices.size
    entry = np.arange(nnz)
    cols = np.repeat(np.arange(n), np.diff(selection.indptr))
    ones = np.ones(nnz)
    gather = sp.csr_matrix((ones, (entry, cols)), shape=(nnz, n))
    scatter = sp.csr_matrix((ones, (selection.indices, entry)), shape=(rows, nnz))
    return gather, scatter


def _symmetric(structure: HorizonQPStructure, p_data: np.ndarray) -> sp.csc_matrix:
    """The full symmetric ``P`` from its upper triangle."""
    upper = structure.p_matrix(p_data)
    return (upper + sp.triu(upper, k=1).T).tocsc()


@dataclass
class _Native:
    """One cvxpy problem, the constant ``P`` data it was built with, and its parameters."""

    layout: SignedRowLayout
    p_data: np.ndarray
    problem: Any
    w: Any
    q: Any
    a: Any
    b_eq: Any
    b_in: Any


class CvxpyHorizonSolver(CachedHorizonSolver[_Native]):
    """The horizon QP through cvxpy, as a parametrised (DPP) problem re-solved every cycle.

    A solve succeeds only for cvxpy's status ``optimal`` (``optimal_inaccurate``,
    infeasibility, limits and solver errors give ``success=False`` with the reference
    clipped to the bounds). ``info`` holds ``iterations``, ``status``, ``solve_time_s`` (the
    whole call), ``setup`` (whether the cvxpy problem was built) and ``solver``.

    Args:
        solver: Any installed cvxpy solver name (``cvxpy.installed_solvers()``), e.g.
            ``"CLARABEL"``, ``"PIQP"`` or ``"OSQP"``; case-insensitive.
        warm_start: Ask the solver to warm-start from the previous solution (solvers that
            cannot warm-start ignore it).
        verbose: Let cvxpy and the solver print their progress.
        solver_options: Extra keyword arguments passed through to ``Problem.solve`` (the
            solver's own settings, e.g. ``{"eps_abs": 1e-9}`` for OSQP); none of
            :data:`RESERVED_OPTIONS`.

    Raises:
        PluginError: If cvxpy is not installed.
        ConfigError: If ``solver`` is not an installed cvxpy solver (the message lists them),
            or ``solver_options`` is not a dictionary or sets a reserved argument.
    """

    name = "cvxpy"
    _logger = logger
    # The parametrised problem holds no state of a solve that ended with a failure status:
    # keep it (an exception still drops it).
    _reset_after_failed_status = False

    def __init__(
        self,
        solver: str = "CLARABEL",
        warm_start: bool = True,
        verbose: bool = False,
        solver_options: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        self._cp: Any = import_cvxpy(MISSING_CVXPY)
        installed = list(self._cp.installed_solvers())
        if not isinstance(solver, str) or solver.upper() not in installed:
            raise ParameterError(
                "solver",
                f"={solver!r} is not an installed cvxpy solver; installed: {choices(installed)}",
            )
        if solver_options is not None and not isinstance(solver_options, dict):
            raise ParameterError(
                "solver_options", f" must be a dictionary, got {type(solver_options).__name__}"
            )
        reserved = set(solver_options or {}) & set(RESERVED_OPTIONS)
        if reserved:
            raise ParameterError(
                "solver_options",
                f" may not set {choices(reserved)} "
                "(they are constructor parameters or fixed by the backend)",
            )
        self.solver = solver.upper()
        self.warm_start = flag_param("warm_start", warm_start)
        self.verbose = flag_param("verbose", verbose)
        self.solver_options: dict[str, Any] = dict(solver_options or {})

    def _needs_setup(
        self, native: _Native, structure: HorizonQPStructure, values: HorizonQPValues
    ) -> bool:
        return super()._needs_setup(native, structure, values) or not np.array_equal(
            native.p_data, values.p_data
        )

    def _errors(self) -> tuple[type[BaseException], ...]:
        return (self._cp.error.SolverError, ValueError, ArithmeticError, RuntimeError)

    def _label(self) -> str:
        return f"cvxpy ({self.solver})"

    def _extra_info(self) -> dict[str, Any]:
        return {"solver": self.solver}

    def _setup(self, structure: HorizonQPStructure, values: HorizonQPValues) -> _Native:
        """Build the parametrised cvxpy problem for one layout and one ``P``, set to ``values``."""
        logger.debug("cvxpy horizon build for structure %s", structure.key)
        cp = self._cp
        layout = SignedRowLayout.build(structure, values)
        n = structure.num_vars
        gather, scatter = _gather_scatter(layout.selection)
        num_eq, num_in = layout.num_eq, layout.num_ineq
        w = cp.Variable(n, name="w")
        q = cp.Parameter(n, name="q")
        a = cp.Parameter(layout.selection.indices.size, name="a")
        entries = cp.multiply(a, gather @ w)
        constraints = []
        b_eq = b_in = None
        if num_eq:
            b_eq = cp.Parameter(num_eq, name="b_eq")
            constraints.append(scatter[:num_eq] @ entries == b_eq)
        if num_in:
            b_in = cp.Parameter(num_in, name="b_in")
            constraints.append(scatter[num_eq:] @ entries <= b_in)
        hessian = cp.psd_wrap(_symmetric(structure, values.p_data))
        objective = cp.Minimize(0.5 * cp.quad_form(w, hessian) + q @ w)
        native = _Native(
            layout=layout,
            p_data=values.p_data.copy(),
            problem=cp.Problem(objective, constraints),
            w=w,
            q=q,
            a=a,
            b_eq=b_eq,
            b_in=b_in,
        )
        self._update(native, values)
        return native

    def _update(self, native: _Native, values: HorizonQPValues) -> None:
        """Write this cycle's numbers into the problem's parameters."""
        layout = native.layout
        native.q.value = values.q
        native.a.value = layout.selection.data(values.c_data)
        b = layout.b(values)
        if native.b_eq is not None:
            native.b_eq.value = b[: layout.num_eq]
        if native.b_in is not None:
            native.b_in.value = b[layout.num_eq :]

    def _solve_native(self, native: _Native) -> NativeOutcome:
        native.problem.solve(
            solver=self.solver,
            warm_start=self.warm_start,
            verbose=self.verbose,
            **self.solver_options,
        )
        status = str(native.problem.status)
        iterations = getattr(native.problem.solver_stats, "num_iters", None)
        iterations = int(iterations) if iterations is not None else 0
        w = native.w.value
        if status != self._cp.OPTIMAL or w is None or not np.all(np.isfinite(w)):
            return NativeOutcome(False, status, iterations)
        x = np.asarray(w, dtype=float)
        return NativeOutcome(True, status, iterations, x, float(native.problem.value))

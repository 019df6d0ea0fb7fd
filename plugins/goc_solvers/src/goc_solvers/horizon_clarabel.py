"""Horizon slot backend: Clarabel's native interior-point solver on the neutral QP form.

Clarabel solves ``min 1/2 w'Pw + q'w  s.t.  A w + s = b, s in K``. The neutral rows
``l <= Cw <= u`` become ``C[eq] w + s = l[eq]`` (zero cone) and ``C[up] w <= u[up]``,
``-C[lo] w <= -l[lo]`` (nonnegative cone) over the rows whose ``u`` (``up``) or ``l``
(``lo``) is finite. While the structure and those finiteness masks are unchanged, the
native solver is updated in place (``DefaultSolver.update``); otherwise it is rebuilt.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from goc_framework.errors import PluginError
from goc_framework.interfaces.options import flag_param, integer_param, real_param
from goc_framework.planning.problems.horizon import HorizonQPStructure, HorizonQPValues
from goc_solvers.horizon_base import (
    CachedHorizonSolver,
    NativeOutcome,
    SignedRowLayout,
)

logger = logging.getLogger(__name__)


@dataclass
class _Native:
    """The native solver and the matrices whose data arrays are rewritten every cycle."""

    solver: Any
    layout: SignedRowLayout
    p: sp.csc_matrix
    a: sp.csc_matrix


class ClarabelHorizonSolver(CachedHorizonSolver[_Native]):
    """The horizon QP with ``clarabel.DefaultSolver``.

    Args:
        tol_gap_abs: Absolute duality-gap tolerance.
        tol_gap_rel: Relative duality-gap tolerance.
        tol_feas: Feasibility tolerance.
        max_iter: Maximum interior-point iterations.
        iterative_refinement: Refine the KKT solves (more accurate, about twice the time).
        update_in_place: Update the native solver when possible instead of rebuilding it.
        verbose: Let Clarabel print its iterations.

    Raises:
        PluginError: If the ``clarabel`` package is not installed.
        ConfigError: A tolerance is not a finite number > 0 or ``max_iter`` not an integer
            >= 1.
    """

    name = "clarabel"
    _logger = logger

    def __init__(
        self,
        tol_gap_abs: float = 1e-8,
        tol_gap_rel: float = 1e-8,
        tol_feas: float = 1e-8,
        max_iter: int = 200,
        iterative_refinement: bool = True,
        update_in_place: bool = True,
        verbose: bool = False,
    ) -> None:
        try:
            import clarabel
        except ImportError as error:
            raise PluginError(
                "the clarabel horizon backend needs clarabel: pip install clarabel"
            ) from error
        super().__init__()
        self._clarabel: Any = clarabel
        self.tol_gap_abs = real_param("tol_gap_abs", tol_gap_abs, low=0.0, strict=True)
        self.tol_gap_rel = real_param("tol_gap_rel", tol_gap_rel, low=0.0, strict=True)
        self.tol_feas = real_param("tol_feas", tol_feas, low=0.0, strict=True)
        self.max_iter = integer_param("max_iter", max_iter)
        self.iterative_refinement = flag_param("iterative_refinement", iterative_refinement)
        self.update_in_place = flag_param("update_in_place", update_in_place)
        self.verbose = flag_param("verbose", verbose)

    def _needs_setup(
        self, native: _Native, structure: HorizonQPStructure, values: HorizonQPValues
    ) -> bool:
        return (
            not self.update_in_place
            or super()._needs_setup(native, structure, values)
            or not native.solver.is_data_update_allowed()
        )

    def _errors(self) -> tuple[type[BaseException], ...]:
        return (Exception,)  # clarabel raises bare Exception on bad data

    def _settings(self) -> Any:
        settings = self._clarabel.DefaultSettings()
        settings.verbose = self.verbose
        settings.tol_gap_abs = self.tol_gap_abs
        settings.tol_gap_rel = self.tol_gap_rel
        settings.tol_feas = self.tol_feas
        settings.max_iter = self.max_iter
        settings.iterative_refinement_enable = self.iterative_refinement
        settings.presolve_enable = False  # infinite rows are dropped here; keeps updates legal
        return settings

    def _setup(self, structure: HorizonQPStructure, values: HorizonQPValues) -> _Native:
        logger.debug("clarabel horizon build for structure %s", structure.key)
        layout = SignedRowLayout.build(structure, values)
        native = _Native(
            solver=None,
            layout=layout,
            p=structure.p_matrix(values.p_data.copy()),
            a=layout.selection.matrix(values.c_data),
        )
        cones = []
        if layout.num_eq:
            cones.append(self._clarabel.ZeroConeT(layout.num_eq))
        if layout.num_ineq:
            cones.append(self._clarabel.NonnegativeConeT(layout.num_ineq))
        native.solver = self._clarabel.DefaultSolver(
            native.p, values.q, native.a, layout.b(values), cones, self._settings()
        )
        return native

    def _update(self, native: _Native, values: HorizonQPValues) -> None:
        """Write this cycle's numbers into the cached matrices and ``DefaultSolver.update``."""
        changed: dict[str, Any] = {}
        if not np.array_equal(native.p.data, values.p_data):
            native.p.data[:] = values.p_data
            changed["P"] = native.p
        native.a.data[:] = native.layout.selection.data(values.c_data)
        native.solver.update(q=values.q, A=native.a, b=native.layout.b(values), **changed)

    def _solve_native(self, native: _Native) -> NativeOutcome:
        solution = native.solver.solve()
        status = str(solution.status)
        iterations = int(solution.iterations)
        if solution.status != self._clarabel.SolverStatus.Solved:
            return NativeOutcome(False, status, iterations)
        x = np.array(solution.x)
        return NativeOutcome(True, status, iterations, x, float(solution.obj_val))

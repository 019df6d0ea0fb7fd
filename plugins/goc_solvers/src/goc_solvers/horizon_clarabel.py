"""Horizon slot backend: Clarabel's native interior-point solver on the neutral QP form.

Clarabel solves ``min 1/2 w'Pw + q'w  s.t.  A w + s = b, s in K``. The neutral rows
``l <= Cw <= u`` become ``C[eq] w + s = l[eq]`` (zero cone) and ``C[up] w <= u[up]``,
``-C[lo] w <= -l[lo]`` (nonnegative cone) over the rows whose ``u`` (``up``) or ``l``
(``lo``) is finite. While the structure and those finiteness masks are unchanged, the
native solver is updated in place (``DefaultSolver.update``); otherwise it is rebuilt.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from goc_framework.errors import PluginError
from goc_framework.problems.horizon import (
    HorizonProblem,
    HorizonQPStructure,
    HorizonQPValues,
    RowSelection,
    fallback_trajectory,
    horizon_qp_structure,
    horizon_qp_values,
    positions_velocities,
)
from goc_framework.slots import HorizonSolution, HorizonSolver

logger = logging.getLogger(__name__)


@dataclass
class _ConicLayout:
    """The rows of Clarabel's ``A`` and ``b`` for one structure and finiteness pattern."""

    key: tuple[Any, ...]
    eq_rows: np.ndarray
    up_rows: np.ndarray
    lo_rows: np.ndarray
    selection: RowSelection

    @classmethod
    def build(cls, structure: HorizonQPStructure, values: HorizonQPValues) -> _ConicLayout:
        is_eq = np.zeros(structure.num_rows, dtype=bool)
        is_eq[structure.eq_rows] = True
        up_rows = np.flatnonzero(~is_eq & np.isfinite(values.u))
        lo_rows = np.flatnonzero(~is_eq & np.isfinite(values.l))
        rows = np.concatenate([structure.eq_rows, up_rows, lo_rows])
        sign = np.concatenate(
            [np.ones(structure.eq_rows.size + up_rows.size), -np.ones(lo_rows.size)]
        )
        return cls(
            key=_layout_key(structure, values),
            eq_rows=structure.eq_rows,
            up_rows=up_rows,
            lo_rows=lo_rows,
            selection=structure.select_rows(rows, sign),
        )

    def b(self, values: HorizonQPValues) -> np.ndarray:
        """Clarabel's ``b`` for this cycle."""
        return np.concatenate(
            [values.l[self.eq_rows], values.u[self.up_rows], -values.l[self.lo_rows]]
        )


def _layout_key(structure: HorizonQPStructure, values: HorizonQPValues) -> tuple[Any, ...]:
    """Structure key plus which row bounds are finite (both decide Clarabel's pattern)."""
    return (
        structure.key,
        np.packbits(np.isfinite(values.l)).tobytes(),
        np.packbits(np.isfinite(values.u)).tobytes(),
    )


@dataclass
class _Native:
    """The native solver and the matrices whose data arrays are rewritten every cycle."""

    solver: Any
    layout: _ConicLayout
    p: sp.csc_matrix
    a: sp.csc_matrix


class ClarabelHorizonSolver(HorizonSolver):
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
    """

    name = "clarabel"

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
        self._clarabel: Any = clarabel
        self.tol_gap_abs = float(tol_gap_abs)
        self.tol_gap_rel = float(tol_gap_rel)
        self.tol_feas = float(tol_feas)
        self.max_iter = int(max_iter)
        self.iterative_refinement = bool(iterative_refinement)
        self.update_in_place = bool(update_in_place)
        self.verbose = bool(verbose)
        self._native: _Native | None = None

    def reset(self) -> None:
        """Drop the cached native solver (the next solve builds it afresh)."""
        self._native = None

    def solve(self, problem: HorizonProblem) -> HorizonSolution:
        """Solve the horizon QP.

        Args:
            problem: The horizon problem.

        Returns:
            The solution; ``success=False`` (reference clipped to the bounds) on failure.
        """
        start = time.perf_counter()
        structure = horizon_qp_structure(problem.structure_key)
        values = horizon_qp_values(problem, structure)
        if not values.is_finite():
            return self._failure(problem, "non-finite problem data", start, rebuilt=False)
        native = self._native
        rebuild = not (
            self.update_in_place
            and native is not None
            and native.layout.key == _layout_key(structure, values)
            and native.solver.is_data_update_allowed()
        )
        try:
            if native is None or rebuild:
                native = self._build(structure, values)
            else:
                _update(native, values)
            solution = native.solver.solve()
        except Exception as error:  # clarabel raises bare Exception on bad data
            self.reset()
            return self._failure(problem, f"clarabel error: {error}", start, rebuilt=rebuild)
        status = str(solution.status)
        info = {
            "iterations": int(solution.iterations),
            "status": status,
            "solve_time_s": time.perf_counter() - start,
            "setup": rebuild,
        }
        if solution.status != self._clarabel.SolverStatus.Solved:
            self.reset()
            return self._failure(problem, status, start, rebuilt=rebuild, info=info)
        positions, velocities = positions_velocities(problem, np.array(solution.x))
        objective = float(solution.obj_val) + values.offset
        return HorizonSolution(True, positions, velocities, objective, info)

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

    def _build(self, structure: HorizonQPStructure, values: HorizonQPValues) -> _Native:
        logger.debug("clarabel horizon build for structure %s", structure.key)
        self._native = None
        layout = _ConicLayout.build(structure, values)
        native = _Native(
            solver=None,
            layout=layout,
            p=structure.p_matrix(values.p_data.copy()),
            a=layout.selection.matrix(values.c_data),
        )
        cones = []
        if layout.eq_rows.size:
            cones.append(self._clarabel.ZeroConeT(int(layout.eq_rows.size)))
        num_ineq = int(layout.up_rows.size + layout.lo_rows.size)
        if num_ineq:
            cones.append(self._clarabel.NonnegativeConeT(num_ineq))
        native.solver = self._clarabel.DefaultSolver(
            native.p, values.q, native.a, layout.b(values), cones, self._settings()
        )
        self._native = native
        return native

    def _failure(
        self,
        problem: HorizonProblem,
        reason: str,
        start: float,
        *,
        rebuilt: bool,
        info: dict[str, Any] | None = None,
    ) -> HorizonSolution:
        logger.warning("clarabel horizon solve failed: %s", reason)
        positions, velocities = fallback_trajectory(problem)
        details = {"iterations": 0, "status": reason, "setup": rebuilt}
        details.update(info or {})
        details["solve_time_s"] = time.perf_counter() - start
        return HorizonSolution(False, positions, velocities, float("nan"), details)


def _update(native: _Native, values: HorizonQPValues) -> None:
    """Write this cycle's numbers into the cached matrices and ``DefaultSolver.update``."""
    changed: dict[str, Any] = {}
    if not np.array_equal(native.p.data, values.p_data):
        native.p.data[:] = values.p_data
        changed["P"] = native.p
    native.a.data[:] = native.layout.selection.data(values.c_data)
    native.solver.update(q=values.q, A=native.a, b=native.layout.b(values), **changed)

"""Horizon slot backend: PIQP's native sparse solver, updated in place between cycles.

The neutral form ``l <= Cw <= u`` of :mod:`goc_framework.planning.problems.horizon` is split once
per structure into PIQP's ``A w = b`` (the structure's equality rows), ``h_l <= G w <= h_u`` (the
other rows with a finite side) and ``x_l <= w <= x_u`` (the rows that are a unit entry on one
variable). While ``structure_key`` (and which rows are open on both sides) is unchanged, every
cycle only writes new numbers into the cached sparse matrices and vectors and calls
``SparseSolver.update`` (``P`` only when ``dt`` or the weights changed).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
import piqp
import scipy.sparse as sp

from goc_framework.interfaces.options import flag_param, integer_param, real_param
from goc_framework.planning.problems.horizon import (
    HorizonQPStructure,
    HorizonQPValues,
    RowSelection,
)
from goc_solvers.horizon_base import CachedHorizonSolver, NativeOutcome

logger = logging.getLogger(__name__)


@dataclass
class _PiqpLayout:
    """How the neutral rows map onto PIQP's data, for one structure and open-row pattern.

    Rows that are open on both sides (``l = -inf``, ``u = +inf``, e.g. ``v_max = inf``) are
    left out of ``G``: PIQP would warn about them on stderr and zero them anyway.
    """

    key: tuple[Any, ...]
    structure: HorizonQPStructure
    eq: RowSelection
    ineq: RowSelection
    bound_rows: np.ndarray
    bound_cols: np.ndarray

    @classmethod
    def build(cls, structure: HorizonQPStructure, values: HorizonQPValues) -> _PiqpLayout:
        special = np.zeros(structure.num_rows, dtype=bool)
        special[structure.bound_rows] = True
        special[structure.eq_rows] = True
        ineq_rows = np.flatnonzero(~special & _bounded_rows(values))
        return cls(
            key=_layout_key(structure, values),
            structure=structure,
            eq=structure.select_rows(structure.eq_rows),
            ineq=structure.select_rows(ineq_rows),
            bound_rows=structure.bound_rows,
            bound_cols=structure.bound_cols,
        )

    def bounds(self, values: HorizonQPValues) -> tuple[np.ndarray, np.ndarray]:
        """``(x_l, x_u)`` for the variables (``+-inf`` where no bound row exists)."""
        n = self.structure.num_vars
        x_l, x_u = np.full(n, -np.inf), np.full(n, np.inf)
        x_l[self.bound_cols] = values.l[self.bound_rows]
        x_u[self.bound_cols] = values.u[self.bound_rows]
        return x_l, x_u


def _bounded_rows(values: HorizonQPValues) -> np.ndarray:
    """Rows with at least one finite side."""
    return np.isfinite(values.l) | np.isfinite(values.u)


def _layout_key(structure: HorizonQPStructure, values: HorizonQPValues) -> tuple[Any, ...]:
    """Structure key plus which rows are bounded (both decide the pattern of ``G``)."""
    return (structure.key, np.packbits(_bounded_rows(values)).tobytes())


@dataclass
class _Native:
    """The native solver and the matrices whose data arrays are rewritten every cycle."""

    solver: Any
    layout: _PiqpLayout
    p: sp.csc_matrix
    g: sp.csc_matrix
    a: sp.csc_matrix | None


class PiqpHorizonSolver(CachedHorizonSolver[_Native]):
    """The horizon QP with ``piqp.SparseSolver``: setup once per structure, then update.

    Args:
        eps_abs: Absolute tolerance on the residuals.
        eps_rel: Relative tolerance on the residuals.
        max_iter: Maximum interior-point iterations.
        verbose: Let PIQP print its iterations.

    Raises:
        ConfigError: ``eps_abs`` is not a finite number > 0, ``eps_rel`` not one >= 0 (as
            PIQP requires), or ``max_iter`` not an integer >= 1.
    """

    name = "piqp"
    _logger = logger

    def __init__(
        self,
        eps_abs: float = 1e-6,
        eps_rel: float = 1e-7,
        max_iter: int = 200,
        verbose: bool = False,
    ) -> None:
        super().__init__()
        self.eps_abs = real_param("eps_abs", eps_abs, low=0.0, strict=True)
        self.eps_rel = real_param("eps_rel", eps_rel, low=0.0)
        self.max_iter = integer_param("max_iter", max_iter)
        self.verbose = flag_param("verbose", verbose)

    def _layout_key(
        self, structure: HorizonQPStructure, values: HorizonQPValues
    ) -> tuple[Any, ...]:
        return _layout_key(structure, values)

    def _setup(self, structure: HorizonQPStructure, values: HorizonQPValues) -> _Native:
        logger.debug("piqp horizon setup for structure %s", structure.key)
        layout = _PiqpLayout.build(structure, values)
        has_eq = layout.eq.rows.size > 0
        native = _Native(
            solver=piqp.SparseSolver(),
            layout=layout,
            p=structure.p_matrix(values.p_data.copy()),
            g=layout.ineq.matrix(values.c_data),
            a=layout.eq.matrix(values.c_data) if has_eq else None,
        )
        settings = native.solver.settings
        settings.eps_abs = self.eps_abs
        settings.eps_rel = self.eps_rel
        settings.max_iter = self.max_iter
        settings.verbose = self.verbose
        x_l, x_u = layout.bounds(values)
        native.solver.setup(
            native.p,
            values.q,
            native.a,
            values.l[layout.eq.rows] if has_eq else None,
            native.g,
            values.l[layout.ineq.rows],
            values.u[layout.ineq.rows],
            x_l,
            x_u,
        )
        return native

    def _update(self, native: _Native, values: HorizonQPValues) -> None:
        """Write this cycle's numbers into the cached matrices and ``SparseSolver.update``."""
        layout = native.layout
        changed: dict[str, Any] = {}
        if not np.array_equal(native.p.data, values.p_data):
            native.p.data[:] = values.p_data
            changed["P"] = native.p
        native.g.data[:] = layout.ineq.data(values.c_data)
        if native.a is not None:
            native.a.data[:] = layout.eq.data(values.c_data)
            changed["A"] = native.a
            changed["b"] = values.l[layout.eq.rows]
        x_l, x_u = layout.bounds(values)
        native.solver.update(
            c=values.q,
            G=native.g,
            h_l=values.l[layout.ineq.rows],
            h_u=values.u[layout.ineq.rows],
            x_l=x_l,
            x_u=x_u,
            **changed,
        )

    def _solve_native(self, native: _Native) -> NativeOutcome:
        status = native.solver.solve()
        result = native.solver.result
        iterations = int(result.info.iter)
        if status != piqp.PIQP_SOLVED:
            return NativeOutcome(False, status.name, iterations)
        x = np.array(result.x)
        return NativeOutcome(True, status.name, iterations, x, float(result.info.primal_obj))

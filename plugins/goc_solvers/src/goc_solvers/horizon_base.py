"""What the horizon backends that cache a native solver between cycles have in common.

:class:`CachedHorizonSolver` is the template of their :meth:`~CachedHorizonSolver.solve`:
build the neutral QP (:func:`~goc_framework.planning.problems.horizon.horizon_qp_structure` and
:func:`~goc_framework.planning.problems.horizon.horizon_qp_values`), refuse non-finite data, set
the native solver up afresh when the layout changed (else update it in place), solve, and
turn the outcome into a :class:`~goc_framework.planning.slots.HorizonSolution` whose ``info`` holds
``iterations``, ``status``, ``solve_time_s`` (the whole call) and ``setup`` (whether the
native solver was set up in this call). A failure returns
:func:`~goc_framework.planning.problems.horizon.fallback_trajectory`. A backend implements the hooks
:meth:`~CachedHorizonSolver._setup`, :meth:`~CachedHorizonSolver._update` and
:meth:`~CachedHorizonSolver._solve_native`, and overrides
:meth:`~CachedHorizonSolver._layout_key` where its layout is not :class:`SignedRowLayout`.

:class:`SignedRowLayout` is the split of the neutral rows ``l <= Cw <= u`` into
``C[eq] w = l[eq]`` and the one-sided rows ``C[up] w <= u[up]``, ``-C[lo] w <= -l[lo]``
used by the backends whose solver takes ``A w (=, <=) b``.
"""

from __future__ import annotations

import logging
import time
from abc import abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar, Generic, Protocol, TypeVar

import numpy as np

from goc_framework.planning.problems.horizon import (
    HorizonProblem,
    HorizonQPStructure,
    HorizonQPValues,
    RowSelection,
    fallback_trajectory,
    horizon_qp_structure,
    horizon_qp_values,
    positions_velocities,
)
from goc_framework.planning.slots import HorizonSolution, HorizonSolver

__all__ = ["CachedHorizonSolver", "NativeOutcome", "SignedRowLayout", "finite_bounds_key"]


class _Keyed(Protocol):
    @property
    def key(self) -> tuple[Any, ...]: ...


class _CachedNative(Protocol):
    @property
    def layout(self) -> _Keyed: ...


NativeT = TypeVar("NativeT", bound=_CachedNative)


@dataclass(frozen=True)
class NativeOutcome:
    """What one call of the native solver gave.

    Attributes:
        ok: Whether it solved the QP (only then are ``x`` and ``objective`` read).
        status: The solver's status as text (``info["status"]``).
        iterations: Iterations the solver took.
        x: The decision vector ``w``.
        objective: ``1/2 w'Pw + q'w`` (the QP's ``offset`` not included).
    """

    ok: bool
    status: str
    iterations: int
    x: np.ndarray | None = None
    objective: float = float("nan")


class CachedHorizonSolver(HorizonSolver, Generic[NativeT]):
    """A horizon backend that keeps its native solver while the layout is unchanged.

    The cached native object (``NativeT``) has a ``layout`` whose ``key`` is the
    :meth:`_layout_key` it was set up for.
    """

    _logger: ClassVar[logging.Logger] = logging.getLogger(__name__)
    """Where failures are logged (a backend sets its own module's logger)."""
    _reset_after_failed_status: ClassVar[bool] = True
    """Drop the native solver after a solve that ended with a failure status (an exception
    always drops it)."""

    def __init__(self) -> None:
        self._native: NativeT | None = None

    def reset(self) -> None:
        """Drop the cached native solver (the next solve sets it up afresh)."""
        self._native = None

    def solve(self, problem: HorizonProblem) -> HorizonSolution:
        """Solve, updating the cached native solver in place when the layout is unchanged.

        Args:
            problem: The horizon problem.

        Returns:
            The solution; ``success=False`` (reference clipped to the bounds) on failure.
        """
        start = time.perf_counter()
        structure = horizon_qp_structure(problem.structure_key)
        values = horizon_qp_values(problem, structure)
        if not values.is_finite():
            return self._failure(problem, "non-finite problem data", start, setup=False)
        native = self._native
        setup = native is None or self._needs_setup(native, structure, values)
        try:
            if native is None or setup:
                self._native = None
                native = self._setup(structure, values)
                self._native = native
            else:
                self._update(native, values)
            outcome = self._solve_native(native)
        except self._errors() as error:
            self.reset()
            return self._failure(problem, f"{self.name} error: {error}", start, setup=setup)
        info: dict[str, Any] = {
            "iterations": outcome.iterations,
            "status": outcome.status,
            "solve_time_s": time.perf_counter() - start,
            "setup": setup,
            **self._extra_info(),
        }
        if not outcome.ok or outcome.x is None:
            if self._reset_after_failed_status:
                self.reset()
            return self._failure(problem, outcome.status, start, setup=setup, info=info)
        positions, velocities = positions_velocities(problem, outcome.x)
        objective = outcome.objective + values.offset
        return HorizonSolution(True, positions, velocities, objective, info)

    # -- hooks ----------------------------------------------------------------------------

    @abstractmethod
    def _setup(self, structure: HorizonQPStructure, values: HorizonQPValues) -> NativeT:
        """A native solver set up for this layout, holding ``values``."""

    @abstractmethod
    def _update(self, native: NativeT, values: HorizonQPValues) -> None:
        """Write this cycle's ``values`` into the cached ``native`` solver."""

    @abstractmethod
    def _solve_native(self, native: NativeT) -> NativeOutcome:
        """Run the native solver and read its outcome."""

    def _layout_key(
        self, structure: HorizonQPStructure, values: HorizonQPValues
    ) -> tuple[Any, ...]:
        """What decides the native data's pattern (the native solver is kept while equal).

        The default, :func:`finite_bounds_key`, fits :class:`SignedRowLayout`.
        """
        return finite_bounds_key(structure, values)

    def _errors(self) -> tuple[type[BaseException], ...]:
        """The exceptions of setup, update and solve that make the solve a failure."""
        return (RuntimeError, ValueError)

    def _needs_setup(
        self, native: NativeT, structure: HorizonQPStructure, values: HorizonQPValues
    ) -> bool:
        """Whether the cached ``native`` solver cannot take ``values`` by an update."""
        return native.layout.key != self._layout_key(structure, values)

    def _label(self) -> str:
        """The backend in log messages."""
        return self.name

    def _extra_info(self) -> dict[str, Any]:
        """Entries added to every solution's ``info``."""
        return {}

    def _failure(
        self,
        problem: HorizonProblem,
        reason: str,
        start: float,
        *,
        setup: bool,
        info: dict[str, Any] | None = None,
    ) -> HorizonSolution:
        self._logger.warning("%s horizon solve failed: %s", self._label(), reason)
        positions, velocities = fallback_trajectory(problem)
        details: dict[str, Any] = {
            "iterations": 0,
            "status": reason,
            "setup": setup,
            **self._extra_info(),
        }
        details.update(info or {})
        details["solve_time_s"] = time.perf_counter() - start
        return HorizonSolution(False, positions, velocities, float("nan"), details)


def finite_bounds_key(structure: HorizonQPStructure, values: HorizonQPValues) -> tuple[Any, ...]:
    """Structure key plus which row bounds are finite (both decide :class:`SignedRowLayout`)."""
    return (
        structure.key,
        np.packbits(np.isfinite(values.l)).tobytes(),
        np.packbits(np.isfinite(values.u)).tobytes(),
    )


@dataclass(frozen=True)
class SignedRowLayout:
    """The neutral rows as ``A w (=, <=) b``, for one structure and finiteness pattern.

    ``A = diag(sign) C[eq, up, lo]`` and ``b = (l[eq], u[up], -l[lo])``: the first
    :attr:`num_eq` rows are equalities, the other :attr:`num_ineq` rows ``<=``.

    Attributes:
        key: :func:`finite_bounds_key` of the pattern.
        eq_rows: Rows kept as equalities ``C w == l``.
        up_rows: Rows with a finite upper bound, ``C w <= u``.
        lo_rows: Rows with a finite lower bound, ``-C w <= -l``.
        selection: The pattern of ``A``.
    """

    key: tuple[Any, ...]
    eq_rows: np.ndarray
    up_rows: np.ndarray
    lo_rows: np.ndarray
    selection: RowSelection

    @classmethod
    def build(cls, structure: HorizonQPStructure, values: HorizonQPValues) -> SignedRowLayout:
        """The layout of ``values``' finiteness pattern."""
        is_eq = np.zeros(structure.num_rows, dtype=bool)
        is_eq[structure.eq_rows] = True
        up_rows = np.flatnonzero(~is_eq & np.isfinite(values.u))
        lo_rows = np.flatnonzero(~is_eq & np.isfinite(values.l))
        rows = np.concatenate([structure.eq_rows, up_rows, lo_rows])
        num_plus = structure.eq_rows.size + up_rows.size
        sign = np.concatenate([np.ones(num_plus), -np.ones(lo_rows.size)])
        return cls(
            key=finite_bounds_key(structure, values),
            eq_rows=np.asarray(structure.eq_rows, dtype=np.intp),
            up_rows=up_rows,
            lo_rows=lo_rows,
            selection=structure.select_rows(rows, sign),
        )

    @property
    def num_eq(self) -> int:
        """Equality rows (the first rows of ``A``)."""
        return int(self.eq_rows.size)

    @property
    def num_ineq(self) -> int:
        """``<=`` rows (the rest of ``A``)."""
        return int(self.up_rows.size + self.lo_rows.size)

    def b(self, values: HorizonQPValues) -> np.ndarray:
        """``b`` for this cycle."""
        return np.concatenate(
            [values.l[self.eq_rows], values.u[self.up_rows], -values.l[self.lo_rows]]
        )

"""The terms of the horizon QP, one block each: its rows of ``C``, their bounds and its cost.

:func:`~goc_framework.planning.problems.horizon.horizon_qp_structure` stacks the blocks of
:data:`TERMS` in their order, which is the order of their rows in ``l <= C w <= u``:

- ``position``: no rows; cost ``w_pos |x_k - ref_pos_k|^2``.
- ``velocity``: ``-v_max <= v_k <= v_max``; cost ``w_vel |v_k - ref_vel_k|^2``.
- ``acceleration``: ``-a_max <= a_k <= a_max``; cost ``w_acc |a_k|^2``.
- ``box``: ``lower <= x_k <= upper``.
- ``separation``: ``n_{k,p} . (x_k[i][:3] - x_k[j][:3]) + s_{k,p} >= min_distance``.
- ``slack``: ``s >= 0``; cost ``w_slack sum(s) + w_slack_quad / 2 |s|^2``.

With ``x_0 = q0`` and ``v_0 = qd0`` substituted, ``v = D1 x / dt + v_off`` and
``a = E1 x / dt^2 + a_off``: ``D1`` is the first difference (``(D1 x)_k = x_k - x_{k-1}``,
``x_0`` dropped), ``E1 = D1 D1`` and ``v_off``, ``a_off`` are the constants from ``q0`` and
``qd0``.

A term is a :class:`HorizonTerm`. Its ``pattern`` (once per structure key) gives the term's rows
at unit scale (``dt = 1``, normals 0) as triplets and, for a cost, its Hessian per unit scale;
its ``values`` (every cycle) give the triplets' values, the rows' bounds and the cost's scale,
linear part and constant. Nothing here knows the other terms or the row offsets.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Protocol

import numpy as np
import scipy.sparse as sp

_NO_INDEX = np.zeros(0, dtype=np.intp)
_NO_INDEX.setflags(write=False)


@dataclass(frozen=True)
class VariableLayout:
    """Where the entries of ``w = (x_1, ..., x_H, s)`` are, for one structure key.

    Attributes:
        horizon: ``H``.
        num_agents: ``M``.
        dof: ``d``, the configuration dimension of one agent.
        pairs: ``(P, 2)`` the agent pairs ``(i, j)`` with separation rows.
        position_dim: Leading entries of a configuration that are a position [m] (the ones
            the separation rows act on).
    """

    horizon: int
    num_agents: int
    dof: int
    pairs: np.ndarray
    position_dim: int

    @property
    def num_pairs(self) -> int:
        """``P``."""
        return len(self.pairs)

    @property
    def num_x(self) -> int:
        """``n_x = H M d`` configuration variables."""
        return self.horizon * self.num_agents * self.dof

    @property
    def num_slack(self) -> int:
        """``n_s = H P`` slacks."""
        return self.horizon * self.num_pairs

    @property
    def num_vars(self) -> int:
        """``n = n_x + n_s``."""
        return self.num_x + self.num_slack

    @property
    def x_vars(self) -> slice:
        """The configurations ``x_1 .. x_H`` in ``w``."""
        return slice(0, self.num_x)

    @property
    def slack_vars(self) -> slice:
        """The slacks ``s`` in ``w``."""
        return slice(self.num_x, self.num_vars)

    @property
    def x_index(self) -> np.ndarray:
        """``(H, M, d)`` the index in ``w`` of every ``x_k[j][:]``."""
        return np.arange(self.num_x).reshape(self.horizon, self.num_agents, self.dof)

    @property
    def slack_index(self) -> np.ndarray:
        """``(H, P)`` the index in ``w`` of every ``s_{k,p}``."""
        return self.num_x + np.arange(self.num_slack).reshape(self.horizon, self.num_pairs)


@dataclass(frozen=True)
class CostPattern:
    """The constant part of a term's cost: the variables it acts on and its Hessian shape.

    Attributes:
        variables: The entries of ``w`` the cost acts on (all configurations or all slacks).
        hessian: Its Hessian on ``w[variables]`` per unit :attr:`CostValues.hessian_scale`.
    """

    variables: slice
    hessian: sp.csr_matrix

    def __post_init__(self) -> None:
        # Shared through the structure cache: make the data read-only.
        self.hessian.data.setflags(write=False)


@dataclass(frozen=True)
class TermPattern:
    """What of a term is constant for one structure key.

    Attributes:
        num_rows: Rows of ``C`` the term owns.
        rows: ``(t,)`` the row of each triplet, counted from the term's first row.
        cols: ``(t,)`` the variable (index into ``w``) of each triplet.
        base: ``(t,)`` the value of each triplet at unit scale (``dt = 1``, normals 0).
        cost: The term's cost; ``None`` for none.
        is_bound: Whether row ``r`` is the single entry ``1`` on variable ``cols[r]`` (so that
            a backend may pass it as a bound on that variable).
    """

    num_rows: int
    rows: np.ndarray
    cols: np.ndarray
    base: np.ndarray
    cost: CostPattern | None = None
    is_bound: bool = False

    def __post_init__(self) -> None:
        # Shared through the structure cache: make every array read-only.
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                value.setflags(write=False)


@dataclass(frozen=True)
class CostValues:
    """A term's share of the cost in one cycle.

    The share is ``1/2 w_v' (hessian_scale H) w_v + q' w_v + offset`` with ``w_v`` the
    pattern's variables and ``H`` its Hessian.

    Attributes:
        hessian_scale: Multiplies the pattern's Hessian (e.g. ``2 w_vel / dt^2`` [1/m^2]).
        q: Linear cost on the pattern's variables.
        offset: Constant cost; ``None`` where the term has none.
    """

    hessian_scale: float
    q: np.ndarray
    offset: float | None


@dataclass(frozen=True)
class TermValues:
    """A term's numbers in one cycle, in the orders of its :class:`TermPattern`.

    Attributes:
        coefficients: ``(t,)`` the triplets' values.
        lower: ``(num_rows,)`` lower row bounds (``-inf`` = open).
        upper: ``(num_rows,)`` upper row bounds (``+inf`` = open).
        cost: Its share of the cost; ``None`` where the term has no cost.
    """

    coefficients: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    cost: CostValues | None = None


class HorizonData(Protocol):
    """The numbers of a horizon problem that the terms read.

    A :class:`~goc_framework.planning.problems.horizon.HorizonProblem` has them; this protocol
    lets the terms read it without importing the module that imports them.
    """

    @property
    def q0(self) -> np.ndarray:
        """``(M, d)`` current configurations [m, rad]."""

    @property
    def qd0(self) -> np.ndarray:
        """``(M, d)`` current velocities [m/s, rad/s]."""

    @property
    def ref_pos(self) -> np.ndarray:
        """``(H, M, d)`` reference configurations at ``t + k dt``, ``k = 1..H``."""

    @property
    def ref_vel(self) -> np.ndarray:
        """``(H, M, d)`` reference velocities at the same instants."""

    @property
    def dt(self) -> float:
        """Step ``dt`` [s]."""

    @property
    def v_max(self) -> np.ndarray:
        """``(d,)`` velocity limits [m/s, rad/s]."""

    @property
    def a_max(self) -> np.ndarray:
        """``(d,)`` acceleration limits [m/s^2, rad/s^2]."""

    @property
    def lower(self) -> np.ndarray:
        """``(d,)`` lower bounds on every ``x_k``."""

    @property
    def upper(self) -> np.ndarray:
        """``(d,)`` upper bounds on every ``x_k``."""

    @property
    def min_distance(self) -> float:
        """Minimum distance between the positions of two agents [m]."""

    @property
    def normals(self) -> np.ndarray:
        """``(H, P, 3)`` unit separation directions ``n_{k,p}``."""

    @property
    def w_pos(self) -> float:
        """Weight of the tracking error [1/m^2]."""

    @property
    def w_vel(self) -> float:
        """Weight of the velocity tracking error [s^2/m^2]."""

    @property
    def w_acc(self) -> float:
        """Weight of the acceleration [s^4/m^2]."""

    @property
    def w_slack(self) -> float:
        """Linear weight of the slacks [1/m]."""

    @property
    def w_slack_quad(self) -> float:
        """Quadratic weight of the slacks [1/m^2]."""


@dataclass(frozen=True)
class HorizonTerm:
    """One term of the QP: its pattern (per structure key) and its values (per cycle).

    Attributes:
        name: What
            :meth:`~goc_framework.planning.problems.horizon.HorizonQPStructure.term_rows`
            knows it by.
        pattern: ``pattern(layout)``, the constant part.
        values: ``values(problem, pattern)``, this cycle's numbers.
    """

    name: str
    pattern: Callable[[VariableLayout], TermPattern]
    values: Callable[[HorizonData, TermPattern], TermValues]


# ------------------------------------------------------------------------------ helpers


def _difference_operator(layout: VariableLayout) -> sp.csr_matrix:
    """``D1`` with ``(D1 x)_k = x_k - x_{k-1}`` (``x_0`` dropped), ``(n_x, n_x)``."""
    num_x, block = layout.num_x, layout.num_agents * layout.dof
    eye = sp.eye(num_x, format="csr")
    return (eye - sp.eye(num_x, k=-block, format="csr")).tocsr()


def _difference_adjoint(y: np.ndarray) -> np.ndarray:
    """``D1' y`` along axis 0: ``z_k = y_k - y_{k+1}`` (``y_{H+1} = 0``)."""
    z = y.copy()
    z[:-1] -= y[1:]
    return z


def _unit_pattern(cols: np.ndarray, cost: CostPattern | None = None) -> TermPattern:
    """Rows ``w[cols[r]]``, one unit entry each (a bound on that variable)."""
    rows = np.arange(cols.size)
    return TermPattern(cols.size, rows, cols, np.ones(cols.size), cost, is_bound=True)


def _difference_pattern(layout: VariableLayout, matrix: sp.csr_matrix) -> TermPattern:
    """Rows ``R x`` for ``R = matrix`` on the configurations, with the cost Hessian ``R' R``."""
    coo = matrix.tocoo()
    cols = layout.x_index.ravel()[coo.col]
    cost = CostPattern(layout.x_vars, (matrix.T @ matrix).tocsr())
    return TermPattern(layout.num_x, coo.row, cols, coo.data, cost)


def _bounds(limit: np.ndarray, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(-limit - offset, limit - offset)``, ``limit`` broadcast to ``offset``'s shape."""
    limit = np.broadcast_to(limit, offset.shape).ravel()
    return -limit - offset.ravel(), limit - offset.ravel()


def _velocity_offset(problem: HorizonData) -> np.ndarray:
    """``(H, M, d)`` ``v_off``: ``-q0 / dt`` at ``k = 1``, 0 after [m/s]."""
    v_off = np.zeros(problem.ref_pos.shape)
    v_off[0] = -problem.q0 / problem.dt
    return v_off


def _acceleration_offset(problem: HorizonData) -> np.ndarray:
    """``(H, M, d)`` ``a_off``: ``-q0 / dt^2 - qd0 / dt``, then ``q0 / dt^2``, 0 [m/s^2]."""
    dt, q0 = problem.dt, problem.q0
    a_off = np.zeros(problem.ref_pos.shape)
    a_off[0] = -q0 / dt**2 - problem.qd0 / dt
    if len(a_off) > 1:
        a_off[1] = q0 / dt**2
    return a_off


# ------------------------------------------------------------------------------ the terms


def position_pattern(layout: VariableLayout) -> TermPattern:
    """No rows; the cost ``w_pos |x - ref_pos|^2`` has the Hessian ``2 w_pos I``."""
    cost = CostPattern(layout.x_vars, sp.eye(layout.num_x, format="csr"))
    return TermPattern(0, _NO_INDEX, _NO_INDEX, np.zeros(0), cost)


def position_values(problem: HorizonData, pattern: TermPattern) -> TermValues:
    """The tracking cost: ``q = -2 w_pos ref_pos``, offset ``w_pos |ref_pos|^2``."""
    w_pos, ref_pos = problem.w_pos, problem.ref_pos
    cost = CostValues(
        hessian_scale=2.0 * w_pos,
        q=(-2.0 * w_pos * ref_pos).ravel(),
        offset=w_pos * float(np.sum(ref_pos**2)),
    )
    return TermValues(pattern.base, np.zeros(0), np.zeros(0), cost)


def velocity_pattern(layout: VariableLayout) -> TermPattern:
    """Rows ``D1 x`` (``dt v_k`` less its constant), ordered like ``x``."""
    return _difference_pattern(layout, _difference_operator(layout))


def velocity_values(problem: HorizonData, pattern: TermPattern) -> TermValues:
    """Rows ``D1 x / dt`` in ``[-v_max - v_off, v_max - v_off]`` [m/s]; the velocity cost.

    The cost ``w_vel |D1 x / dt + v_off - ref_vel|^2`` has the Hessian ``2 w_vel / dt^2
    D1' D1``, ``q = 2 w_vel / dt D1' (v_off - ref_vel)`` and the offset
    ``w_vel |v_off - ref_vel|^2``.
    """
    dt, w_vel = problem.dt, problem.w_vel
    v_off = _velocity_offset(problem)
    vel_err = v_off - problem.ref_vel
    cost = CostValues(
        hessian_scale=2.0 * w_vel / dt**2,
        q=((2.0 * w_vel / dt) * _difference_adjoint(vel_err)).ravel(),
        offset=w_vel * float(np.sum(vel_err**2)),
    )
    lower, upper = _bounds(problem.v_max, v_off)
    return TermValues(pattern.base / dt, lower, upper, cost)


def acceleration_pattern(layout: VariableLayout) -> TermPattern:
    """Rows ``E1 x = D1 D1 x`` (``dt^2 a_k`` less its constant), ordered like ``x``."""
    d1 = _difference_operator(layout)
    return _difference_pattern(layout, (d1 @ d1).tocsr())


def acceleration_values(problem: HorizonData, pattern: TermPattern) -> TermValues:
    """Rows ``E1 x / dt^2`` in ``[-a_max - a_off, a_max - a_off]`` [m/s^2]; the cost.

    The cost ``w_acc |E1 x / dt^2 + a_off|^2`` has the Hessian ``2 w_acc / dt^4 E1' E1``,
    ``q = 2 w_acc / dt^2 E1' a_off`` and the offset ``w_acc |a_off|^2``.
    """
    dt, w_acc = problem.dt, problem.w_acc
    a_off = _acceleration_offset(problem)
    cost = CostValues(
        hessian_scale=2.0 * w_acc / dt**4,
        q=((2.0 * w_acc / dt**2) * _difference_adjoint(_difference_adjoint(a_off))).ravel(),
        offset=w_acc * float(np.sum(a_off**2)),
    )
    lower, upper = _bounds(problem.a_max, a_off)
    return TermValues(pattern.base / dt**2, lower, upper, cost)


def box_pattern(layout: VariableLayout) -> TermPattern:
    """Rows ``x``, a unit entry each, ordered like ``x``."""
    return _unit_pattern(layout.x_index.ravel())


def box_values(problem: HorizonData, pattern: TermPattern) -> TermValues:
    """Rows ``x_k`` in ``[lower, upper]`` [m, rad]."""
    shape = problem.ref_pos.shape
    lower = np.broadcast_to(problem.lower, shape).ravel()
    upper = np.broadcast_to(problem.upper, shape).ravel()
    return TermValues(pattern.base, lower, upper)


def separation_pattern(layout: VariableLayout) -> TermPattern:
    """Rows ``n_{k,p} . (x_k[i][:3] - x_k[j][:3]) + s_{k,p}``, ordered ``[k][p]``.

    The triplets are the normals' entries, ordered ``[k][p][+n, -n]``, then the slacks'.
    """
    i, j, dim = layout.pairs[:, 0], layout.pairs[:, 1], layout.position_dim
    x = layout.x_index
    row = np.arange(layout.num_slack).reshape(layout.horizon, layout.num_pairs)
    normal_cols = np.concatenate([x[:, i, :dim], x[:, j, :dim]], axis=-1)  # (H, P, 2 dim)
    normal_rows = np.broadcast_to(row[..., None], normal_cols.shape)
    return TermPattern(
        num_rows=layout.num_slack,
        rows=np.concatenate([normal_rows.ravel(), row.ravel()]),
        cols=np.concatenate([normal_cols.ravel(), layout.slack_index.ravel()]),
        base=np.concatenate([np.zeros(normal_cols.size), np.ones(layout.num_slack)]),
    )


def separation_values(problem: HorizonData, pattern: TermPattern) -> TermValues:
    """Rows ``n . (x_k[i] - x_k[j])[:3] + s`` in ``[min_distance, inf)`` [m]."""
    normals = np.concatenate([problem.normals, -problem.normals], axis=-1).ravel()
    coefficients = np.concatenate([normals, pattern.base[normals.size :]])
    lower = np.full(pattern.num_rows, problem.min_distance)
    return TermValues(coefficients, lower, np.full(pattern.num_rows, np.inf))


def slack_pattern(layout: VariableLayout) -> TermPattern:
    """Rows ``s``, a unit entry each; the cost's Hessian ``w_slack_quad I``."""
    cost = CostPattern(layout.slack_vars, sp.eye(layout.num_slack, format="csr"))
    return _unit_pattern(layout.slack_index.ravel(), cost)


def slack_values(problem: HorizonData, pattern: TermPattern) -> TermValues:
    """Rows ``s`` in ``[0, inf)`` [m]; the cost ``w_slack sum(s) + w_slack_quad / 2 |s|^2``."""
    num = pattern.num_rows
    cost = CostValues(problem.w_slack_quad, np.full(num, problem.w_slack), offset=None)
    return TermValues(pattern.base, np.zeros(num), np.full(num, np.inf), cost)


TERMS: tuple[HorizonTerm, ...] = (
    HorizonTerm("position", position_pattern, position_values),
    HorizonTerm("velocity", velocity_pattern, velocity_values),
    HorizonTerm("acceleration", acceleration_pattern, acceleration_values),
    HorizonTerm("box", box_pattern, box_values),
    HorizonTerm("separation", separation_pattern, separation_values),
    HorizonTerm("slack", slack_pattern, slack_values),
)
"""The terms of the horizon QP, in the order of their rows in ``C``."""

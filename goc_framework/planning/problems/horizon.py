"""The short receding-horizon tracking QP (paper Sec. III-C c), as a pure builder.

Every agent ``j`` of ``M`` has a configuration ``q = (x, y, z, theta)`` (``d = 4``). The
decision vector is

    ``w = (x_1[0], ..., x_1[M-1], x_2[0], ..., x_H[M-1], s)``

with ``x_k[j]`` the configuration of agent ``j`` at ``t + k dt`` (``k = 1..H``, stacked
``[k][j][:]``) and one slack ``s_{k,p} >= 0`` per separation row (pair ``p`` at step
``k``, stacked ``[k][p]``). With ``x_0 = q0`` and ``v_0 = qd0``,

    ``v_k = (x_k - x_{k-1}) / dt``,  ``a_k = (v_k - v_{k-1}) / dt``,

the QP is

    ``min  sum_k w_pos |x_k - ref_pos_k|^2 + w_vel |v_k - ref_vel_k|^2 + w_acc |a_k|^2``
    ``     + w_slack sum(s) + w_slack_quad / 2 |s|^2``

    ``s.t. |v_k| <= v_max,  |a_k| <= a_max,  lower <= x_k <= upper,``
    ``     n_{k,p} . (x_k[i][:3] - x_k[j][:3]) + s_{k,p} >= min_distance,  s >= 0,``

where ``n_{k,p}`` is a unit direction between the agents of pair ``p = (i, j)``. Since
``|y| >= n . y`` for a unit ``n``, a satisfied separation row (``s = 0``) implies
``|x_k[i][:3] - x_k[j][:3]| >= min_distance``.

The pairs are every ``i < j`` unless the problem is given fewer: :func:`pairs_in_range`
keeps only those that can come within ``min_distance`` over the horizon at all (the rows of
the others hold whatever the solution), so the QP grows with the agents that are near each
other rather than with ``M^2``.

The neutral form handed to backends is :class:`SparseQP`:
``min 1/2 w'Pw + q'w + offset  s.t.  l <= Cw <= u``. Its sparsity depends only on
:attr:`HorizonProblem.structure_key`; :class:`HorizonQPStructure` (built once per key) holds
the patterns and :func:`horizon_qp_values` the numbers that change between cycles, so a
backend can update a native solver in place.

It is one module of over 500 lines because the problem, its neutral sparse form (structure
and values, split for in-place updates) and its solution share the one layout of ``w`` that
every horizon backend depends on.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, fields
from functools import lru_cache
from typing import Any

import numpy as np
import scipy.sparse as sp

from goc_framework.errors import GocError, choices

POSITION_DIM = 3
"""Leading entries of a configuration that are a position [m] (used for separation)."""
DEGENERATE_NORM = 1e-9
"""A relative position shorter than this [m] has no direction."""
FALLBACK_AXIS = np.array([1.0, 0.0, 0.0])
"""Separation direction when neither the prediction nor ``q0`` gives one."""
FALLBACK_AXIS.setflags(write=False)
PAIR_RANGE_MARGIN = 1e-3
"""Added to the range of :func:`pairs_in_range` [m] (rounding)."""

WEIGHT_NAMES = ("w_pos", "w_vel", "w_acc", "w_slack", "w_slack_quad")
"""Keyword weights accepted by :func:`build_horizon_problem`."""


_ARRAY_FIELDS = frozenset(
    {"q0", "qd0", "ref_pos", "ref_vel", "v_max", "a_max", "lower", "upper", "normals"}
)


@dataclass
class HorizonSolution:
    """Result of the short-horizon QP.

    Attributes:
        success: Whether the QP solved.
        positions: ``(H, M, d)`` configurations at ``t + k dt``, ``k = 1..H``.
        velocities: ``(H, M, d)`` velocities at the same instants.
        objective: QP objective.
        info: Backend-specific extras.
    """

    success: bool
    positions: np.ndarray
    velocities: np.ndarray
    objective: float = float("nan")
    info: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class HorizonLimits:
    """The limits of the horizon QP, as one value.

    Attributes:
        v_max: ``(d,)`` velocity limits ``|v_k| <= v_max`` [m/s, rad/s] (``inf`` = none).
        a_max: ``(d,)`` acceleration limits ``|a_k| <= a_max`` [m/s^2, rad/s^2].
        lower: ``(d,)`` lower bounds on every ``x_k`` (``-inf`` = none).
        upper: ``(d,)`` upper bounds on every ``x_k`` (``+inf`` = none).
        min_distance: Minimum distance between the positions ``q[:3]`` of any two agents [m].
    """

    v_max: np.ndarray
    a_max: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    min_distance: float


class HorizonProblemError(GocError, ValueError):
    """Inputs of the horizon problem have inconsistent shapes or invalid values."""


def pairs_in_range(
    q0: np.ndarray, v_max: np.ndarray, dt: float, horizon: int, min_distance: float
) -> np.ndarray:
    """The agent pairs ``(i, j)``, ``i < j``, that can come within ``min_distance``.

    Within ``H`` steps an agent moves at most ``H dt |v_max[:3]|`` (every ``|v_k| <=
    v_max``), so a pair with ``|q0[i][:3] - q0[j][:3]| > min_distance + 2 H dt
    |v_max[:3]|`` satisfies its separation rows at every feasible solution: those rows are
    left out.

    Args:
        q0: ``(M, d)`` current configurations [m, rad].
        v_max: ``(d,)`` velocity limits [m/s, rad/s].
        dt: Step [s].
        horizon: ``H``.
        min_distance: Minimum distance between agents [m].

    Returns:
        ``(P, 2)`` agent indices, in :func:`itertools.combinations` order.
    """
    q0 = np.asarray(q0, dtype=float)
    i, j = agent_pairs(q0.shape[0])
    reach = 2.0 * horizon * dt * float(np.linalg.norm(np.asarray(v_max, float)[:POSITION_DIM]))
    gap = np.linalg.norm(q0[i, :POSITION_DIM] - q0[j, :POSITION_DIM], axis=-1)
    near = gap <= min_distance + reach + PAIR_RANGE_MARGIN
    return np.stack([i[near], j[near]], axis=1)


def agent_pairs(num_agents: int) -> tuple[np.ndarray, np.ndarray]:
    """Agent pairs ``p = (i, j)``, ``i < j``, in :func:`itertools.combinations` order.

    Args:
        num_agents: ``M``.

    Returns:
        ``(i, j)``, two integer arrays of shape ``(P,)`` with ``P = M (M - 1) / 2``.
    """
    pairs = np.array(list(itertools.combinations(range(num_agents), 2)), dtype=np.intp)
    pairs = pairs.reshape(-1, 2)
    return pairs[:, 0], pairs[:, 1]


def _pairs(pairs: np.ndarray | None, num_agents: int) -> np.ndarray:
    """``pairs`` as a read-only ``(P, 2)`` integer array (``None``: every pair), checked.

    Raises:
        HorizonProblemError: A pair that is not ``(i, j)`` with ``0 <= i < j < M``, or pairs
            out of :func:`itertools.combinations` order or repeated.
    """
    if pairs is None:
        i, j = agent_pairs(num_agents)
        out = np.stack([i, j], axis=1)
    else:
        out = np.array(pairs, dtype=np.intp).reshape(-1, 2)
        bad = (out[:, 0] < 0) | (out[:, 0] >= out[:, 1]) | (out[:, 1] >= num_agents)
        if np.any(bad):
            raise HorizonProblemError(
                f"pairs must be (i, j) with 0 <= i < j < M = {num_agents}, "
                f"got {out[bad][0].tolist()}"
            )
        code = out[:, 0] * num_agents + out[:, 1]
        if np.any(np.diff(code) <= 0):
            raise HorizonProblemError("pairs must be in itertools.combinations order, once each")
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class HorizonProblem:
    """One built horizon QP (see the module docstring for the math).

    Attributes:
        q0: ``(M, d)`` current configurations [m, rad].
        qd0: ``(M, d)`` current velocities [m/s, rad/s].
        ref_pos: ``(H, M, d)`` reference configurations at ``t + k dt``, ``k = 1..H``.
        ref_vel: ``(H, M, d)`` reference velocities at the same instants.
        dt: Step ``dt`` [s].
        v_max: ``(d,)`` velocity limits ``|v_k| <= v_max`` [m/s, rad/s] (``inf`` = none).
        a_max: ``(d,)`` acceleration limits ``|a_k| <= a_max`` [m/s^2, rad/s^2].
        lower: ``(d,)`` lower bounds on every ``x_k`` (``-inf`` = none).
        upper: ``(d,)`` upper bounds on every ``x_k`` (``+inf`` = none).
        min_distance: Minimum distance between the positions ``q[:3]`` of any two agents [m].
        normals: ``(H, P, 3)`` unit separation directions ``n_{k,p}``.
        pairs: ``(P, 2)`` the agent pairs ``(i, j)``, ``i < j``, with separation rows, in
            :func:`itertools.combinations` order; ``None``: every pair.
        w_pos: Weight of the tracking error [1/m^2].
        w_vel: Weight of the velocity tracking error [s^2/m^2].
        w_acc: Weight of the acceleration [s^4/m^2].
        w_slack: Linear weight of the separation slacks [1/m].
        w_slack_quad: Small quadratic weight of the slacks (strict convexity) [1/m^2].
    """

    q0: np.ndarray
    qd0: np.ndarray
    ref_pos: np.ndarray
    ref_vel: np.ndarray
    dt: float
    v_max: np.ndarray
    a_max: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    min_distance: float
    normals: np.ndarray
    w_pos: float = 1.0
    w_vel: float = 0.01
    w_acc: float = 1e-3
    w_slack: float = 1e4
    w_slack_quad: float = 1e-2
    pairs: np.ndarray | None = None

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "pairs":
                object.__setattr__(self, "pairs", _pairs(value, np.shape(self.q0)[0]))
            elif f.name in _ARRAY_FIELDS:
                array = np.array(value, dtype=float)
                array.setflags(write=False)
                object.__setattr__(self, f.name, array)
            else:
                object.__setattr__(self, f.name, float(value))
        self._validate()

    def _validate(self) -> None:
        if self.q0.ndim != 2 or self.q0.shape[1] < POSITION_DIM:
            raise HorizonProblemError(f"q0 must be (M, d) with d >= 3, got {self.q0.shape}")
        m, d = self.q0.shape
        h = self.ref_pos.shape[0] if self.ref_pos.ndim == 3 else 0
        expected = {
            "qd0": (m, d),
            "ref_pos": (h, m, d),
            "ref_vel": (h, m, d),
            "v_max": (d,),
            "a_max": (d,),
            "lower": (d,),
            "upper": (d,),
            "normals": (h, len(self.pairs), POSITION_DIM),
        }
        for name, shape in expected.items():
            if getattr(self, name).shape != shape:
                raise HorizonProblemError(
                    f"{name} must have shape {shape}, got {getattr(self, name).shape}"
                )
        if h < 1:
            raise HorizonProblemError("the horizon H must be at least 1 step")
        if not self.dt > 0.0:
            raise HorizonProblemError(f"dt must be > 0 [s], got {self.dt}")
        if np.any(self.v_max < 0.0) or np.any(self.a_max < 0.0):
            raise HorizonProblemError("v_max and a_max must be >= 0")
        if np.any(self.lower > self.upper):
            raise HorizonProblemError("lower must be <= upper")

    @property
    def horizon(self) -> int:
        """``H``, the number of steps."""
        return int(self.ref_pos.shape[0])

    @property
    def num_agents(self) -> int:
        """``M``."""
        return int(self.q0.shape[0])

    @property
    def dof(self) -> int:
        """``d``, the configuration dimension of one agent."""
        return int(self.q0.shape[1])

    @property
    def num_pairs(self) -> int:
        """``P``, the pairs with separation rows (``M (M - 1) / 2`` for all of them)."""
        return len(self.pairs)  # type: ignore[arg-type]

    @property
    def structure_key(self) -> tuple[int, int, int, tuple[tuple[int, int], ...]]:
        """``(H, M, d, pairs)``: the QP's sparsity depends only on this."""
        pairs = tuple((int(i), int(j)) for i, j in self.pairs)  # type: ignore[union-attr]
        return (self.horizon, self.num_agents, self.dof, pairs)


def separation_normals(
    q0: np.ndarray, predicted: np.ndarray, pairs: np.ndarray | None = None
) -> np.ndarray:
    """Unit directions ``n_{k,p}`` of ``predicted_k[i][:3] - predicted_k[j][:3]``.

    A direction shorter than :data:`DEGENERATE_NORM` falls back to ``q0[i][:3] - q0[j][:3]``,
    and if that is degenerate too, to :data:`FALLBACK_AXIS`.

    Args:
        q0: ``(M, d)`` current configurations.
        predicted: ``(H, M, d)`` predicted configurations.
        pairs: ``(P, 2)`` agent pairs; ``None``: every pair.

    Returns:
        ``(H, P, 3)`` unit vectors.
    """
    pairs = _pairs(pairs, q0.shape[0])
    i, j = pairs[:, 0], pairs[:, 1]
    diff = predicted[:, i, :POSITION_DIM] - predicted[:, j, :POSITION_DIM]  # (H, P, 3)
    current = q0[i, :POSITION_DIM] - q0[j, :POSITION_DIM]  # (P, 3)
    current_norm = np.linalg.norm(current, axis=-1, keepdims=True)
    fallback = np.where(
        current_norm > DEGENERATE_NORM,
        current / np.maximum(current_norm, DEGENERATE_NORM),
        FALLBACK_AXIS,
    )
    norm = np.linalg.norm(diff, axis=-1, keepdims=True)
    return np.where(
        norm > DEGENERATE_NORM, diff / np.maximum(norm, DEGENERATE_NORM), fallback[None]
    )


def build_horizon_problem(
    q0: np.ndarray,
    qd0: np.ndarray,
    ref_pos: np.ndarray,
    ref_vel: np.ndarray,
    dt: float,
    limits: HorizonLimits,
    previous: np.ndarray | None = None,
    pairs: np.ndarray | None = None,
    **weights: float,
) -> HorizonProblem:
    """Build the horizon QP, linearising the separation around a predicted trajectory.

    The prediction is ``previous`` shifted by one step (``previous[1:]`` followed by a copy
    of ``previous[-1]``) when given, else ``ref_pos``.

    Args:
        q0: ``(M, d)`` current configurations [m, rad].
        qd0: ``(M, d)`` current velocities [m/s, rad/s].
        ref_pos: ``(H, M, d)`` reference at ``t + k dt``, ``k = 1..H``.
        ref_vel: ``(H, M, d)`` reference velocities.
        dt: Step [s].
        limits: The velocity, acceleration, box and separation limits.
        previous: ``(H, M, d)`` positions of the previous cycle's solution (at
            ``t - dt + k dt``), unshifted; ``None`` to linearise around the reference.
        pairs: ``(P, 2)`` the agent pairs with separation rows (:func:`pairs_in_range`);
            ``None``: every pair.
        **weights: Any of :data:`WEIGHT_NAMES`.

    Returns:
        The problem.

    Raises:
        HorizonProblemError: On an unknown weight or inconsistent shapes.
    """
    unknown = set(weights) - set(WEIGHT_NAMES)
    if unknown:
        raise HorizonProblemError(
            f"unknown weight(s) {choices(unknown)}; valid: {choices(WEIGHT_NAMES)}"
        )
    q0 = np.asarray(q0, dtype=float)
    ref_pos = np.asarray(ref_pos, dtype=float)
    if previous is None:
        predicted = ref_pos
    else:
        previous = np.asarray(previous, dtype=float)
        if previous.shape != ref_pos.shape:
            raise HorizonProblemError(
                f"previous must have shape {ref_pos.shape}, got {previous.shape}"
            )
        predicted = np.concatenate([previous[1:], previous[-1:]], axis=0)
    if q0.ndim != 2 or predicted.ndim != 3 or predicted.shape[1:] != q0.shape:
        raise HorizonProblemError(
            f"q0 (M, d) and ref_pos (H, M, d) disagree: {q0.shape} vs {ref_pos.shape}"
        )
    return HorizonProblem(
        q0=q0,
        qd0=qd0,
        ref_pos=ref_pos,
        ref_vel=ref_vel,
        dt=dt,
        v_max=limits.v_max,
        a_max=limits.a_max,
        lower=limits.lower,
        upper=limits.upper,
        min_distance=limits.min_distance,
        normals=separation_normals(q0, predicted, pairs),
        pairs=pairs,
        **weights,
    )


@dataclass
class SparseQP:
    """A QP ``min 1/2 w'Pw + q'w + offset  s.t.  l <= Cw <= u``.

    Attributes:
        P: ``(n, n)`` CSC, the **upper triangle** (diagonal included) of the symmetric
            positive semidefinite Hessian.
        q: ``(n,)`` linear cost.
        C: ``(m, n)`` CSC constraint matrix.
        l: ``(m,)`` lower bounds (``-inf`` = open; ``l == u`` for an equality).
        u: ``(m,)`` upper bounds (``+inf`` = open).
        offset: Constant cost term, so that the objective equals the modelled cost.
    """

    P: sp.csc_matrix
    q: np.ndarray
    C: sp.csc_matrix
    l: np.ndarray  # noqa: E741
    u: np.ndarray
    offset: float = 0.0

    def objective(self, w: np.ndarray) -> float:
        """``1/2 w'Pw + q'w + offset`` with ``P`` symmetrised from its upper triangle."""
        pw = self.P @ w
        quad = 2.0 * float(w @ pw) - float(self.P.diagonal() @ (w * w))
        return 0.5 * quad + float(self.q @ w) + self.offset


@dataclass(frozen=True)
class RowSelection:
    """The pattern of ``diag(sign) C[rows]`` and where its data comes from in ``C.data``.

    ``data = data_sign * c_data[data_index]`` gives the CSC data of the selection.

    Attributes:
        rows: ``(r,)`` selected rows of ``C`` (repeats allowed).
        shape: ``(r, n)``.
        indptr: CSC column pointers.
        indices: CSC row indices.
        data_index: Index of each stored entry into ``C.data``.
        data_sign: ``+-1`` per stored entry.
    """

    rows: np.ndarray
    shape: tuple[int, int]
    indptr: np.ndarray
    indices: np.ndarray
    data_index: np.ndarray
    data_sign: np.ndarray

    def data(self, c_data: np.ndarray) -> np.ndarray:
        """The selection's CSC data for ``C``'s data array ``c_data``."""
        return self.data_sign * c_data[self.data_index]

    def matrix(self, c_data: np.ndarray) -> sp.csc_matrix:
        """The selection as a CSC matrix (explicit zeros kept)."""
        return sp.csc_matrix((self.data(c_data), self.indices, self.indptr), shape=self.shape)


@dataclass(frozen=True)
class HorizonQPStructure:
    """What is constant for one :attr:`HorizonProblem.structure_key`: patterns and templates.

    ``P``'s data is ``2 (w_pos p_pos + w_vel / dt^2 p_vel + w_acc / dt^4 p_acc)
    + w_slack_quad p_slack`` on one fixed upper-triangle pattern. ``C``'s data is built from
    triplets (``c_base`` scaled by ``1/dt`` on the velocity rows and ``1/dt^2`` on the
    acceleration rows, normals on the separation rows) permuted by ``c_perm`` into CSC order.

    Attributes:
        key: ``(H, M, d, P)``.
        num_x: ``n_x = H M d`` configuration variables.
        num_slack: ``n_s = H P`` slacks.
        pair_i: ``(P,)`` first agent of each pair.
        pair_j: ``(P,)`` second agent of each pair.
        p_indptr: CSC column pointers of ``P`` (upper triangle).
        p_indices: CSC row indices of ``P``.
        p_pos: ``P`` data of ``I`` on the ``x`` block (the tracking term per unit weight).
        p_vel: ``P`` data of ``D1' D1`` (the velocity term at ``dt = 1``).
        p_acc: ``P`` data of ``E1' E1`` (the acceleration term at ``dt = 1``).
        p_slack: ``P`` data of ``I`` on the slack block.
        c_indptr: CSC column pointers of ``C``.
        c_indices: CSC row indices of ``C``.
        c_base: Triplet values at ``dt = 1`` (separation normals left 0).
        c_perm: ``C.data = triplets[c_perm]``.
        tri_vel: Triplets of the velocity rows.
        tri_acc: Triplets of the acceleration rows.
        tri_sep: Triplets of the normals in the separation rows, ordered ``[k][p][+n, -n]``.
        rows_vel: Rows ``v_k`` (``n_x`` of them, ordered like ``x``).
        rows_acc: Rows ``a_k``.
        rows_box: Rows ``lower <= x_k <= upper``.
        rows_sep: Rows of the separation, ordered ``[k][p]``.
        rows_slack: Rows ``s >= 0``.
        bound_rows: Rows that are a unit entry on one variable (box and slack rows).
        bound_cols: The variable of each of ``bound_rows``.
        eq_rows: Rows that are always equalities (none: ``x_0`` is substituted).
    """

    key: tuple[int, int, int, int]
    num_x: int
    num_slack: int
    pair_i: np.ndarray
    pair_j: np.ndarray
    p_indptr: np.ndarray
    p_indices: np.ndarray
    p_pos: np.ndarray
    p_vel: np.ndarray
    p_acc: np.ndarray
    p_slack: np.ndarray
    c_indptr: np.ndarray
    c_indices: np.ndarray
    c_base: np.ndarray
    c_perm: np.ndarray
    tri_vel: slice
    tri_acc: slice
    tri_sep: slice
    rows_vel: slice
    rows_acc: slice
    rows_box: slice
    rows_sep: slice
    rows_slack: slice
    bound_rows: np.ndarray
    bound_cols: np.ndarray
    eq_rows: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))

    def __post_init__(self) -> None:
        # Shared through a cache: make every array read-only.
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                value.setflags(write=False)

    @property
    def num_vars(self) -> int:
        """``n = n_x + n_s``."""
        return self.num_x + self.num_slack

    @property
    def num_rows(self) -> int:
        """``m``, the rows of ``C``."""
        return self.rows_slack.stop

    def p_matrix(self, p_data: np.ndarray) -> sp.csc_matrix:
        """``P`` (upper triangle) as CSC for its data array ``p_data``."""
        n = self.num_vars
        return sp.csc_matrix((p_data, self.p_indices, self.p_indptr), shape=(n, n))

    def c_matrix(self, c_data: np.ndarray) -> sp.csc_matrix:
        """``C`` as CSC for its data array ``c_data`` (explicit zeros kept)."""
        shape = (self.num_rows, self.num_vars)
        return sp.csc_matrix((c_data, self.c_indices, self.c_indptr), shape=shape)

    def select_rows(self, rows: np.ndarray, sign: np.ndarray | None = None) -> RowSelection:
        """The pattern of ``diag(sign) C[rows]`` with a map from ``C.data`` to its data.

        Args:
            rows: Row indices of ``C`` (repeats allowed).
            sign: ``+-1`` per selected row; ``None`` for all ``+1``.

        Returns:
            The selection (build it once per structure, apply it every cycle).
        """
        rows = np.asarray(rows, dtype=np.intp)
        sign = np.ones(rows.size) if sign is None else np.asarray(sign, dtype=float)
        # Tag each stored entry with (its index + 1) so that the selection's data says where
        # it came from; explicit zeros in C cannot be lost this way.
        tag = self.c_matrix(np.arange(1.0, self.c_indices.size + 1.0)).tocsr()
        picked = (sp.diags(sign) @ tag[rows]).tocsc()
        picked.sort_indices()
        return RowSelection(
            rows=rows,
            shape=(int(rows.size), self.num_vars),
            indptr=picked.indptr.astype(np.intp),
            indices=picked.indices.astype(np.intp),
            data_index=(np.abs(picked.data) - 1.0).astype(np.intp),
            data_sign=np.sign(picked.data),
        )


@dataclass
class HorizonQPValues:
    """The numbers of one cycle's QP, in the fixed orders of a :class:`HorizonQPStructure`.

    Attributes:
        p_data: Data of ``P`` (upper triangle, fixed pattern; changes only with ``dt`` or
            the weights).
        q: ``(n,)`` linear cost.
        c_data: Data of ``C`` (fixed pattern).
        l: ``(m,)`` lower row bounds.
        u: ``(m,)`` upper row bounds.
        offset: Constant cost term.
    """

    p_data: np.ndarray
    q: np.ndarray
    c_data: np.ndarray
    l: np.ndarray  # noqa: E741
    u: np.ndarray
    offset: float

    def is_finite(self) -> bool:
        """Whether the data has no NaN and no infinity except in open row bounds."""
        arrays = (self.p_data, self.q, self.c_data, np.asarray(self.offset))
        return bool(
            all(np.isfinite(a).all() for a in arrays)
            and not np.isnan(self.l).any()
            and not np.isnan(self.u).any()
            and not np.any(self.l == np.inf)
            and not np.any(self.u == -np.inf)
        )


def _difference_operator(num_x: int, block: int) -> sp.csr_matrix:
    """``D1`` with ``(D1 x)_k = x_k - x_{k-1}`` (``x_0`` dropped), blocks of ``block``."""
    eye = sp.eye(num_x, format="csr")
    return (eye - sp.eye(num_x, k=-block, format="csr")).tocsr()


@lru_cache(maxsize=32)
def horizon_qp_structure(
    key: tuple[int, int, int, tuple[tuple[int, int], ...]],
) -> HorizonQPStructure:
    """Build the constant part of the QP for one structure key (cached).

    Args:
        key: ``(H, M, d, pairs)`` from :attr:`HorizonProblem.structure_key`.

    Returns:
        The structure.

    Raises:
        HorizonProblemError: If a pair is not ``(i, j)`` with ``0 <= i < j < M``, in order.
    """
    h, m, d = (int(v) for v in key[:3])
    pairs = _pairs(np.asarray(key[3], dtype=np.intp).reshape(-1, 2), m)
    pair_i, pair_j = pairs[:, 0], pairs[:, 1]
    num_pairs = len(pairs)
    block = m * d
    num_x, num_slack = h * block, h * num_pairs
    n = num_x + num_slack

    d1 = _difference_operator(num_x, block)  # (n_x, n_x)
    e1 = (d1 @ d1).tocsr()  # second difference, x_0 and x_{-1} dropped

    # P: dense once per structure (n_x is small), then the union of upper-triangle patterns.
    dd = (d1.T @ d1).toarray()
    ee = (e1.T @ e1).toarray()
    eye = np.eye(num_x)
    cols, rows = np.nonzero(np.triu((dd != 0) | (ee != 0) | (eye != 0)).T)  # CSC order
    p_indices = np.concatenate([rows, num_x + np.arange(num_slack)]).astype(np.intp)
    p_cols = np.concatenate([cols, num_x + np.arange(num_slack)])
    p_indptr = np.concatenate([[0], np.cumsum(np.bincount(p_cols, minlength=n))]).astype(np.intp)
    pad = np.zeros(num_slack)
    p_pos = np.concatenate([eye[rows, cols], pad])
    p_vel = np.concatenate([dd[rows, cols], pad])
    p_acc = np.concatenate([ee[rows, cols], pad])
    p_slack = np.concatenate([np.zeros(rows.size), np.ones(num_slack)])

    # C triplets: velocity, acceleration, box, separation (normals, then slack), slack rows.
    d1c, e1c = d1.tocoo(), e1.tocoo()
    x_index = np.arange(num_x).reshape(h, m, d)
    sep_row = np.arange(num_slack).reshape(h, num_pairs)
    sep_cols = np.concatenate(
        [x_index[:, pair_i, :POSITION_DIM], x_index[:, pair_j, :POSITION_DIM]], axis=-1
    )  # (H, P, 6)
    sep_rows = np.broadcast_to(sep_row[..., None], sep_cols.shape)
    slack_cols = num_x + np.arange(num_slack)
    r_vel, r_acc, r_box = 0, num_x, 2 * num_x
    r_sep, r_slack = 3 * num_x, 3 * num_x + num_slack
    tri_rows = np.concatenate(
        [
            r_vel + d1c.row,
            r_acc + e1c.row,
            r_box + np.arange(num_x),
            r_sep + sep_rows.ravel(),
            r_sep + np.arange(num_slack),
            r_slack + np.arange(num_slack),
        ]
    )
    tri_cols = np.concatenate(
        [d1c.col, e1c.col, np.arange(num_x), sep_cols.ravel(), slack_cols, slack_cols]
    )
    c_base = np.concatenate(
        [d1c.data, e1c.data, np.ones(num_x), np.zeros(sep_cols.size), np.ones(2 * num_slack)]
    )
    n_vel, n_acc = d1c.nnz, e1c.nnz
    tri_sep = slice(n_vel + n_acc + num_x, n_vel + n_acc + num_x + sep_cols.size)
    num_rows = 3 * num_x + 2 * num_slack
    tag = sp.coo_matrix(
        (np.arange(1.0, tri_rows.size + 1.0), (tri_rows, tri_cols)), shape=(num_rows, n)
    ).tocsc()
    tag.sort_indices()
    return HorizonQPStructure(
        key=key,
        num_x=num_x,
        num_slack=num_slack,
        pair_i=pair_i,
        pair_j=pair_j,
        p_indptr=p_indptr,
        p_indices=p_indices,
        p_pos=p_pos,
        p_vel=p_vel,
        p_acc=p_acc,
        p_slack=p_slack,
        c_indptr=tag.indptr.astype(np.intp),
        c_indices=tag.indices.astype(np.intp),
        c_base=c_base,
        c_perm=(tag.data - 1.0).astype(np.intp),
        tri_vel=slice(0, n_vel),
        tri_acc=slice(n_vel, n_vel + n_acc),
        tri_sep=tri_sep,
        rows_vel=slice(r_vel, r_vel + num_x),
        rows_acc=slice(r_acc, r_acc + num_x),
        rows_box=slice(r_box, r_box + num_x),
        rows_sep=slice(r_sep, r_sep + num_slack),
        rows_slack=slice(r_slack, r_slack + num_slack),
        bound_rows=np.concatenate([r_box + np.arange(num_x), r_slack + np.arange(num_slack)]),
        bound_cols=np.arange(n, dtype=np.intp),
    )


def _difference_adjoint(y: np.ndarray) -> np.ndarray:
    """``D1' y`` along axis 0: ``z_k = y_k - y_{k+1}`` (``y_{H+1} = 0``)."""
    z = y.copy()
    z[:-1] -= y[1:]
    return z


def _dynamics_offsets(problem: HorizonProblem) -> tuple[np.ndarray, np.ndarray]:
    """Constant parts of ``v = D1 x / dt + v_off`` and ``a = D1^2 x / dt^2 + a_off``.

    Returns:
        ``(v_off, a_off)``, each ``(H, M, d)``.
    """
    dt, q0, qd0 = problem.dt, problem.q0, problem.qd0
    v_off = np.zeros(problem.ref_pos.shape)
    a_off = np.zeros(problem.ref_pos.shape)
    v_off[0] = -q0 / dt
    a_off[0] = -q0 / dt**2 - qd0 / dt
    if problem.horizon > 1:
        a_off[1] = q0 / dt**2
    return v_off, a_off


def horizon_qp_values(
    problem: HorizonProblem, structure: HorizonQPStructure | None = None
) -> HorizonQPValues:
    """The per-cycle numbers of the QP (vectorised, no loops over entries).

    Args:
        problem: The problem.
        structure: Its structure (``horizon_qp_structure(problem.structure_key)`` if
            ``None``).

    Returns:
        The values in the structure's fixed orders.

    Raises:
        HorizonProblemError: If ``structure`` belongs to another structure key.
    """
    if structure is None:
        structure = horizon_qp_structure(problem.structure_key)
    elif structure.key != problem.structure_key:
        raise HorizonProblemError(
            f"structure {structure.key} does not match the problem's {problem.structure_key}"
        )
    dt = problem.dt
    h, m = problem.horizon, problem.num_agents
    s = structure
    p_data = (
        2.0 * problem.w_pos * s.p_pos
        + (2.0 * problem.w_vel / dt**2) * s.p_vel
        + (2.0 * problem.w_acc / dt**4) * s.p_acc
        + problem.w_slack_quad * s.p_slack
    )

    v_off, a_off = _dynamics_offsets(problem)
    vel_err = v_off - problem.ref_vel  # (H, M, d)
    q_x = (
        -2.0 * problem.w_pos * problem.ref_pos
        + (2.0 * problem.w_vel / dt) * _difference_adjoint(vel_err)
        + (2.0 * problem.w_acc / dt**2) * _difference_adjoint(_difference_adjoint(a_off))
    )
    q = np.concatenate([q_x.ravel(), np.full(s.num_slack, problem.w_slack)])
    offset = (
        problem.w_pos * float(np.sum(problem.ref_pos**2))
        + problem.w_vel * float(np.sum(vel_err**2))
        + problem.w_acc * float(np.sum(a_off**2))
    )

    triplets = s.c_base.copy()
    triplets[s.tri_vel] /= dt
    triplets[s.tri_acc] /= dt**2
    triplets[s.tri_sep] = np.concatenate([problem.normals, -problem.normals], axis=-1).ravel()
    c_data = triplets[s.c_perm]

    v_max = np.broadcast_to(problem.v_max, (h, m, problem.dof)).ravel()
    a_max = np.broadcast_to(problem.a_max, (h, m, problem.dof)).ravel()
    lower = np.broadcast_to(problem.lower, (h, m, problem.dof)).ravel()
    upper = np.broadcast_to(problem.upper, (h, m, problem.dof)).ravel()
    v_off, a_off = v_off.ravel(), a_off.ravel()
    sep = np.full(s.num_slack, problem.min_distance)
    zeros, inf = np.zeros(s.num_slack), np.full(s.num_slack, np.inf)
    l_rows = np.concatenate([-v_max - v_off, -a_max - a_off, lower, sep, zeros])
    u_rows = np.concatenate([v_max - v_off, a_max - a_off, upper, inf, inf])
    return HorizonQPValues(p_data=p_data, q=q, c_data=c_data, l=l_rows, u=u_rows, offset=offset)


def horizon_qp(problem: HorizonProblem) -> SparseQP:
    """The problem in the neutral form :class:`SparseQP`.

    Args:
        problem: The problem.

    Returns:
        The QP; its decision vector is laid out as in the module docstring.
    """
    structure = horizon_qp_structure(problem.structure_key)
    values = horizon_qp_values(problem, structure)
    return SparseQP(
        P=structure.p_matrix(values.p_data),
        q=values.q,
        C=structure.c_matrix(values.c_data),
        l=values.l,
        u=values.u,
        offset=values.offset,
    )


def positions_velocities(problem: HorizonProblem, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities of a decision vector.

    Args:
        problem: The problem ``w`` belongs to.
        w: ``(n,)`` decision vector (slacks are ignored).

    Returns:
        ``(positions, velocities)``, each ``(H, M, d)``: ``x_k`` and
        ``v_k = (x_k - x_{k-1}) / dt`` with ``x_0 = q0``.
    """
    shape = problem.ref_pos.shape
    positions = np.asarray(w, dtype=float)[: int(np.prod(shape))].reshape(shape)
    previous = np.concatenate([problem.q0[None], positions[:-1]], axis=0)
    return positions, (positions - previous) / problem.dt


def fallback_trajectory(problem: HorizonProblem) -> tuple[np.ndarray, np.ndarray]:
    """What a backend returns when its solve fails: the reference clipped to the bounds.

    Args:
        problem: The problem.

    Returns:
        ``(positions, velocities)``, each ``(H, M, d)``; velocities are the finite
        differences of the clipped positions (starting at ``q0``).
    """
    positions = np.clip(problem.ref_pos, problem.lower, problem.upper)
    return positions_velocities(problem, positions.ravel())


def implied_slack(problem: HorizonProblem, positions: np.ndarray) -> np.ndarray:
    """The smallest slacks ``s >= 0`` that make every separation row hold at ``positions``.

    Args:
        problem: The problem.
        positions: ``(H, M, d)`` configurations ``x_k``.

    Returns:
        ``(H P,)`` slacks ``s_{k,p} = max(0, min_distance - n_{k,p} . (x_k[i] - x_k[j])[:3])``,
        stacked ``[k][p]`` like the decision vector's slack block.
    """
    i, j = problem.pairs[:, 0], problem.pairs[:, 1]  # type: ignore[index]
    diff = positions[:, i, :POSITION_DIM] - positions[:, j, :POSITION_DIM]  # (H, P, 3)
    separation = np.einsum("kpc,kpc->kp", problem.normals, diff)
    return np.maximum(problem.min_distance - separation, 0.0).ravel()


def solution_quality(problem: HorizonProblem, solution: HorizonSolution) -> tuple[float, float]:
    """How optimal and how feasible a backend's solution is, from the problem alone.

    Only ``solution.positions`` is read (not its velocities, slacks or objective), so every
    backend is measured the same way. The decision vector is completed with
    :func:`implied_slack`, the smallest nonnegative slacks that make each separation row
    hold: separation is soft in this QP, and a shortfall is priced in the objective (by
    ``w_slack`` and ``w_slack_quad``) rather than counted as a violation.

    Args:
        problem: The problem.
        solution: A solution of ``problem`` (anything with ``positions`` of shape
            ``(H, M, d)``).

    Returns:
        ``(objective, violation)``. ``objective`` is the QP objective (the modelled cost,
        offset included, as in :class:`HorizonSolution`) at ``(positions, implied slack)``.
        ``violation`` is the largest amount by which a row of the neutral form
        ``l <= C w <= u`` is violated at that point, in the row's units: the velocity limits
        ``|v_k| <= v_max`` [m/s], acceleration limits ``|a_k| <= a_max`` [m/s^2] (with
        ``x_0 = q0``, ``v_0 = qd0``) and bounds ``lower <= x_k <= upper`` [m]; the separation
        and slack rows hold by construction. It is 0 for a feasible point. Both are ``inf``
        if a position is not finite.

    Raises:
        HorizonProblemError: If the positions do not have shape ``(H, M, d)``.
    """
    positions = np.asarray(solution.positions, dtype=float)
    if positions.shape != problem.ref_pos.shape:
        raise HorizonProblemError(
            f"positions must have shape {problem.ref_pos.shape}, got {positions.shape}"
        )
    if not np.all(np.isfinite(positions)):
        return float("inf"), float("inf")
    qp = horizon_qp(problem)
    w = np.concatenate([positions.ravel(), implied_slack(problem, positions)])
    rows = qp.C @ w
    excess = np.maximum(qp.l - rows, rows - qp.u)  # open sides give -inf
    return qp.objective(w), float(np.max(excess, initial=0.0))

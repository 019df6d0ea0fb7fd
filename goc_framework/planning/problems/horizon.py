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
backend can update a native solver in place. Both are stacked by :func:`stack_terms` from one
block per term (position, velocity, acceleration, box, separation, slack:
:data:`~goc_framework.planning.problems.horizon_terms.TERMS`), each of which gives its rows,
their bounds and its share of the cost.
"""

from __future__ import annotations

import functools
import itertools
import operator
from dataclasses import dataclass, field, fields
from functools import lru_cache
from typing import Any

import numpy as np
import scipy.sparse as sp

from goc_framework.errors import GocError, choices
from goc_framework.planning.problems.horizon_terms import (
    TERMS,
    CostPattern,
    CostValues,
    HorizonTerm,
    TermPattern,
    TermValues,
    VariableLayout,
)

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

StructureKey = tuple[int, int, int, tuple[tuple[int, int], ...]]
"""``(H, M, d, pairs)``: what the QP's sparsity depends on."""

_NO_INDEX = np.zeros(0, dtype=np.intp)
_NO_INDEX.setflags(write=False)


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
            "normals": (h, self.num_pairs, POSITION_DIM),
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
    def structure_key(self) -> StructureKey:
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


def _prediction(q0: np.ndarray, ref_pos: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
    """``previous`` shifted by one step (its last step repeated), or ``ref_pos`` if ``None``.

    Args:
        q0: ``(M, d)`` current configurations [m, rad].
        ref_pos: ``(H, M, d)`` reference configurations.
        previous: ``(H, M, d)`` the previous cycle's positions, unshifted, or ``None``.

    Returns:
        ``(H, M, d)`` the predicted configurations.

    Raises:
        HorizonProblemError: On inconsistent shapes.
    """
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
    return predicted


def _check_weights(weights: dict[str, float]) -> None:
    """Refuse a weight that is not one of :data:`WEIGHT_NAMES`.

    Raises:
        HorizonProblemError: On an unknown weight.
    """
    unknown = set(weights) - set(WEIGHT_NAMES)
    if unknown:
        raise HorizonProblemError(
            f"unknown weight(s) {choices(unknown)}; valid: {choices(WEIGHT_NAMES)}"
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

    Args:
        q0: ``(M, d)`` current configurations [m, rad].
        qd0: ``(M, d)`` current velocities [m/s, rad/s].
        ref_pos: ``(H, M, d)`` reference at ``t + k dt``, ``k = 1..H``.
        ref_vel: ``(H, M, d)`` reference velocities.
        dt: Step [s].
        limits: The velocity, acceleration, box and separation limits.
        previous: ``(H, M, d)`` positions of the previous cycle's solution (at
            ``t - dt + k dt``), unshifted: the prediction is ``previous[1:]`` followed by a
            copy of ``previous[-1]``; ``None`` to linearise around ``ref_pos``.
        pairs: ``(P, 2)`` the agent pairs with separation rows (:func:`pairs_in_range`);
            ``None``: every pair.
        **weights: Any of :data:`WEIGHT_NAMES`.

    Returns:
        The problem.

    Raises:
        HorizonProblemError: On an unknown weight or inconsistent shapes.
    """
    _check_weights(weights)
    q0, ref_pos = np.asarray(q0, dtype=float), np.asarray(ref_pos, dtype=float)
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
        normals=separation_normals(q0, _prediction(q0, ref_pos, previous), pairs),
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
class StackedCost:
    """A term's cost at its place in ``P`` and ``q``.

    Attributes:
        variables: The entries of ``w`` (and ``q``) it acts on.
        p_template: Its Hessian per unit scale as data on ``P``'s pattern.
    """

    variables: slice
    p_template: np.ndarray


@dataclass(frozen=True)
class StackedTerm:
    """One term of :data:`~goc_framework.planning.problems.horizon_terms.TERMS` in the QP.

    Attributes:
        term: The term.
        pattern: Its pattern for the structure's layout.
        rows: Its rows of ``C``.
        cost: Its cost; ``None`` for a term without one.
    """

    term: HorizonTerm
    pattern: TermPattern
    rows: slice
    cost: StackedCost | None


@dataclass(frozen=True)
class HorizonQPStructure:
    """What is constant for one :attr:`HorizonProblem.structure_key`: the stacked terms.

    ``P``'s data is ``sum_t hessian_scale_t p_template_t`` over the terms ``t`` with a cost,
    on one fixed upper-triangle pattern. ``C``'s data is the terms' triplet values, stacked in
    term order, permuted by ``c_perm`` into CSC order.

    Attributes:
        key: ``(H, M, d, pairs)``.
        layout: Where the entries of ``w`` are.
        terms: The terms, in the order of their rows in ``C``.
        num_rows: ``m``, the rows of ``C``.
        p_indptr: CSC column pointers of ``P`` (upper triangle).
        p_indices: CSC row indices of ``P``.
        c_indptr: CSC column pointers of ``C``.
        c_indices: CSC row indices of ``C``.
        c_perm: ``C.data = triplets[c_perm]`` for the stacked triplet values.
        bound_rows: Rows that are a unit entry on one variable (box and slack rows).
        bound_cols: The variable of each of ``bound_rows``.
        eq_rows: Rows that are always equalities (none: ``x_0`` is substituted).
    """

    key: StructureKey
    layout: VariableLayout
    terms: tuple[StackedTerm, ...]
    num_rows: int
    p_indptr: np.ndarray
    p_indices: np.ndarray
    c_indptr: np.ndarray
    c_indices: np.ndarray
    c_perm: np.ndarray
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
        return self.layout.num_vars

    def term_rows(self, name: str) -> slice:
        """The rows of ``C`` of the term ``name`` (e.g. ``"velocity"``: ``v_k``, like ``x``).

        Raises:
            KeyError: If no term has that name.
        """
        for stacked in self.terms:
            if stacked.term.name == name:
                return stacked.rows
        raise KeyError(f"no horizon term {name!r}; valid: {[t.term.name for t in self.terms]}")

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


def _variable_layout(key: StructureKey) -> VariableLayout:
    """The layout of ``w`` for a structure key, its pairs checked.

    Raises:
        HorizonProblemError: If a pair is not ``(i, j)`` with ``0 <= i < j < M``, in order.
    """
    h, m, d = (int(v) for v in key[:3])
    pairs = _pairs(np.asarray(key[3], dtype=np.intp).reshape(-1, 2), m)
    return VariableLayout(h, m, d, pairs, POSITION_DIM)


def _consecutive(sizes: list[int]) -> list[slice]:
    """Back-to-back slices of the given sizes, starting at 0."""
    ends = np.cumsum([0, *sizes])
    return [slice(int(a), int(b)) for a, b in itertools.pairwise(ends)]


def _c_pattern(
    patterns: list[TermPattern], rows: list[slice], shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``C``'s CSC pattern and the permutation of the stacked triplets into its data.

    Returns:
        ``(c_indptr, c_indices, c_perm)``.
    """
    tri_rows = np.concatenate([r.start + p.rows for p, r in zip(patterns, rows, strict=True)])
    tri_cols = np.concatenate([p.cols for p in patterns])
    tags = np.arange(1.0, tri_rows.size + 1.0)
    tag = sp.coo_matrix((tags, (tri_rows, tri_cols)), shape=shape).tocsc()
    tag.sort_indices()
    return tag.indptr.astype(np.intp), tag.indices.astype(np.intp), (tag.data - 1.0).astype(np.intp)


def _embedded_hessian(cost: CostPattern, num_vars: int) -> sp.csr_matrix:
    """A cost's Hessian (per unit scale) as an ``(n, n)`` matrix on all of ``w``."""
    hessian, start = cost.hessian.tocoo(), cost.variables.start
    entries = (hessian.data, (hessian.row + start, hessian.col + start))
    return sp.coo_matrix(entries, shape=(num_vars, num_vars)).tocsr()


def _upper_union(hessians: list[sp.csr_matrix], num_vars: int) -> sp.csc_matrix:
    """The union of the nonzero patterns of the ``(n, n)`` matrices' upper triangles, as CSC."""
    upper = [abs(sp.triu(h)) for h in hessians]
    empty = sp.csc_matrix((num_vars, num_vars))
    union = functools.reduce(operator.add, upper).tocsc() if upper else empty
    union.eliminate_zeros()
    union.sort_indices()
    return union


def _stacked_cost(
    cost: CostPattern | None, hessian: sp.csr_matrix | None, pattern: sp.csc_matrix
) -> StackedCost | None:
    """A cost with its embedded Hessian read out on ``P``'s ``pattern`` (``None``: none)."""
    if cost is None or hessian is None:
        return None
    cols = np.repeat(np.arange(pattern.shape[1]), np.diff(pattern.indptr))
    template = np.asarray(hessian[pattern.indices, cols], dtype=float).ravel()
    return StackedCost(cost.variables, template)


def _p_pattern(
    patterns: list[TermPattern], num_vars: int
) -> tuple[np.ndarray, np.ndarray, list[StackedCost | None]]:
    """``P``'s CSC pattern (the union of the costs' upper triangles) and each cost on it.

    Returns:
        ``(p_indptr, p_indices, costs)``, ``costs`` one per pattern (``None`` without cost).
    """
    hessians = [None if p.cost is None else _embedded_hessian(p.cost, num_vars) for p in patterns]
    union = _upper_union([h for h in hessians if h is not None], num_vars)
    costs = [_stacked_cost(p.cost, h, union) for p, h in zip(patterns, hessians, strict=True)]
    return union.indptr.astype(np.intp), union.indices.astype(np.intp), costs


def _bound_rows(patterns: list[TermPattern], rows: list[slice]) -> tuple[np.ndarray, np.ndarray]:
    """The rows that are a unit entry on one variable, and that variable.

    Returns:
        ``(bound_rows, bound_cols)``.
    """
    bound = [(p, r) for p, r in zip(patterns, rows, strict=True) if p.is_bound]
    bound_rows = [np.arange(r.start, r.stop, dtype=np.intp) for _, r in bound]
    bound_cols = [p.cols.astype(np.intp) for p, _ in bound]
    return np.concatenate([_NO_INDEX, *bound_rows]), np.concatenate([_NO_INDEX, *bound_cols])


def stack_terms(key: StructureKey, terms: tuple[HorizonTerm, ...]) -> HorizonQPStructure:
    """Stack the blocks of ``terms`` into one QP structure, computing where each goes.

    Term ``t`` owns the rows ``r_t .. r_t + num_rows_t`` of ``C`` with ``r_t`` the rows of the
    terms before it; ``P`` and ``q`` sum the terms' costs.

    Args:
        key: ``(H, M, d, pairs)`` from :attr:`HorizonProblem.structure_key`.
        terms: The terms, in the order of their rows.

    Returns:
        The structure.

    Raises:
        HorizonProblemError: If a pair is not ``(i, j)`` with ``0 <= i < j < M``, in order.
    """
    layout = _variable_layout(key)
    patterns = [term.pattern(layout) for term in terms]
    rows = _consecutive([p.num_rows for p in patterns])
    num_rows = rows[-1].stop if rows else 0
    p_indptr, p_indices, costs = _p_pattern(patterns, layout.num_vars)
    c_indptr, c_indices, c_perm = _c_pattern(patterns, rows, (num_rows, layout.num_vars))
    bound_rows, bound_cols = _bound_rows(patterns, rows)
    stacked = zip(terms, patterns, rows, costs, strict=True)
    return HorizonQPStructure(
        key=key,
        layout=layout,
        terms=tuple(StackedTerm(*parts) for parts in stacked),
        num_rows=num_rows,
        p_indptr=p_indptr,
        p_indices=p_indices,
        c_indptr=c_indptr,
        c_indices=c_indices,
        c_perm=c_perm,
        bound_rows=bound_rows,
        bound_cols=bound_cols,
    )


@lru_cache(maxsize=32)
def horizon_qp_structure(key: StructureKey) -> HorizonQPStructure:
    """The constant part of the QP for one structure key (cached): :data:`TERMS` stacked.

    Args:
        key: ``(H, M, d, pairs)`` from :attr:`HorizonProblem.structure_key`.

    Returns:
        The structure.

    Raises:
        HorizonProblemError: If a pair is not ``(i, j)`` with ``0 <= i < j < M``, in order.
    """
    return stack_terms(key, TERMS)


def _costs(
    structure: HorizonQPStructure, values: list[TermValues]
) -> list[tuple[StackedCost, CostValues]]:
    """Each term's cost with its values this cycle, in term order.

    Raises:
        ValueError: If a term's values and its pattern disagree on whether it has a cost.
    """
    out = []
    for stacked, value in zip(structure.terms, values, strict=True):
        if (stacked.cost is None) != (value.cost is None):
            raise ValueError(f"horizon term {stacked.term.name!r}: cost in pattern xor values")
        if stacked.cost is not None and value.cost is not None:
            out.append((stacked.cost, value.cost))
    return out


def _linear_cost(num_vars: int, costs: list[tuple[StackedCost, CostValues]]) -> np.ndarray:
    """``q``: on each set of variables, the sum of the costs' ``q`` in term order."""
    shares: dict[tuple[int, int], list[np.ndarray]] = {}
    for stacked, cost in costs:
        variables = stacked.variables
        shares.setdefault((variables.start, variables.stop), []).append(cost.q)
    q = np.zeros(num_vars)
    for (start, stop), parts in shares.items():
        q[start:stop] = functools.reduce(operator.add, parts)
    return q


def _checked_structure(
    problem: HorizonProblem, structure: HorizonQPStructure | None
) -> HorizonQPStructure:
    """``structure``, or the problem's own if ``None``.

    Raises:
        HorizonProblemError: If ``structure`` belongs to another structure key.
    """
    if structure is None:
        return horizon_qp_structure(problem.structure_key)
    if structure.key != problem.structure_key:
        raise HorizonProblemError(
            f"structure {structure.key} does not match the problem's {problem.structure_key}"
        )
    return structure


def horizon_qp_values(
    problem: HorizonProblem, structure: HorizonQPStructure | None = None
) -> HorizonQPValues:
    """The per-cycle numbers of the QP: every term's values, stacked (no loops over entries).

    The costs are summed in term order without a starting zero (which would turn a term's
    ``-0.0`` into ``0.0``).

    Args:
        problem: The problem.
        structure: Its structure (``horizon_qp_structure(problem.structure_key)`` if
            ``None``).

    Returns:
        The values in the structure's fixed orders.

    Raises:
        HorizonProblemError: If ``structure`` belongs to another structure key.
    """
    structure = _checked_structure(problem, structure)
    values = [s.term.values(problem, s.pattern) for s in structure.terms]
    costs = _costs(structure, values)
    offsets = [cost.offset for _, cost in costs if cost.offset is not None]
    hessians = [cost.hessian_scale * stacked.p_template for stacked, cost in costs]
    return HorizonQPValues(
        p_data=functools.reduce(operator.add, hessians) if hessians else np.zeros(0),
        q=_linear_cost(structure.num_vars, costs),
        c_data=np.concatenate([v.coefficients for v in values])[structure.c_perm],
        l=np.concatenate([v.lower for v in values]),
        u=np.concatenate([v.upper for v in values]),
        offset=functools.reduce(operator.add, offsets) if offsets else 0.0,
    )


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

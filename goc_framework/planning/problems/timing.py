"""The agent-splines (timing) subproblem: its definition and exact evaluation.

Agent ``j`` follows a cubic Hermite spline from its current configuration ``x0_j`` (row 0
of ``points[j]``) through its ordered waypoints (rows ``1..N_j``). Segment ``i`` lasts
``tau_j(i)`` [s] and knot ``l`` is passed with velocity ``V_j(l)``. The problem is

``min_{tau, V} J(tau, V) = sum_j sum_i tau_j(i) + accel_weight * sum_j sum_i c_j(i)``

where ``c_j(i)`` is :func:`~goc_framework.planning.splines.segment_acceleration_cost` of segment
``i`` (with ``dim_weights``), subject to ``V_j(0) = v0_j``, ``V_j(N_j) = 0``,
``V_j(l + 1) = 0`` where ``stops[j][l]``, ``tau_min <= tau <= tau_max`` and the inter-agent
rows on the arrival times ``t_j(l) = sum_{i=0}^{l} tau_j(i)``:
``t_{j_a}(l_a) + gap <= t_{j_b}(l_b)`` (``le``) and ``t_{j_a}(l_a) = t_{j_b}(l_b)`` (``eq``).

For fixed ``tau`` the velocities enter ``J`` as a strictly convex quadratic, separable per
axis, whose normal equations are tridiagonal; :class:`TimingModel` eliminates them exactly
(variable projection), giving ``f(tau) = min_V J(tau, V)`` with its exact gradient
(envelope theorem) and Hessian. Taus of all agents are *stacked* agent after agent into
one vector ``x`` of length ``sum_j N_j``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, TypeVar

import numpy as np
from scipy.linalg import lapack

from goc_framework.errors import GocError

__all__ = [
    "TimingModel",
    "TimingProblem",
    "TimingProblemError",
    "arrival_matrix",
    "constraint_matrices",
    "constraint_violation",
    "objective_and_gradient",
    "objective_gradient_hessian",
    "optimal_velocities",
    "rest_to_rest_duration",
    "segment_mixed_derivatives",
    "segment_tau_derivatives",
    "solution_quality",
    "stack_taus",
    "timing_model",
    "total_objective",
    "unstack_taus",
]

_Real = TypeVar("_Real", float, np.ndarray)
"""A float or a float array (:func:`rest_to_rest_duration` takes and returns either)."""


@dataclass
class TimingSolution:
    """Result of the timing subproblem.

    Attributes:
        success: Whether the solve converged to a feasible point.
        taus: Per agent, time deltas ``Delta_j`` of shape ``(N_j,)`` [s].
        velocities: Per agent, waypoint velocities ``V_j`` of shape ``(N_j + 1, d)``
            (row 0 = current velocity, last row = 0) [m/s, rad/s].
        objective: ``sum tau + w_a * acceleration cost``.
        iterations: Outer iterations.
        info: Backend-specific extras.
    """

    success: bool
    taus: list[np.ndarray]
    velocities: list[np.ndarray]
    objective: float
    iterations: int = 0
    info: dict[str, Any] = field(default_factory=dict)


class TimingProblemError(GocError, ValueError):
    """A timing problem (or a tau vector given to it) has inconsistent shapes or values."""


def _frozen(arr: np.ndarray) -> np.ndarray:
    """Mark ``arr`` read-only and return it."""
    arr.setflags(write=False)
    return arr


def _rows(value: np.ndarray | Sequence[Sequence[int]] | None, name: str) -> np.ndarray:
    """Normalise a list of ``(j_a, l_a, j_b, l_b)`` rows to an int array ``(n, 4)``."""
    if value is None:
        return np.zeros((0, 4), dtype=int)
    arr = np.asarray(value)
    if arr.size == 0:
        return np.zeros((0, 4), dtype=int)
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise TimingProblemError(f"{name} must have shape (n, 4), got {arr.shape}")
    as_int = arr.astype(int)
    if not np.array_equal(as_int, arr):
        raise TimingProblemError(f"{name} must hold integers")
    return as_int


@dataclass(frozen=True, eq=False)
class TimingProblem:
    """The timing subproblem of one planning cycle (a pure value; arrays are read-only).

    Attributes:
        points: Per agent ``j``, shape ``(N_j + 1, d)``: row 0 the current configuration
            ``x0_j``, rows ``1..N_j`` its ordered waypoints (``N_j = 0``: idle) [m, rad].
        v0: Per agent, the current velocity ``(d,)`` [m/s, rad/s].
        stops: Per agent, bool ``(N_j,)``: waypoint ``l`` (row ``l + 1``) is passed at rest.
            The last waypoint is always passed at rest.
        le: Int rows ``(j_a, l_a, j_b, l_b)``: ``t_{j_a}(l_a) + gap <= t_{j_b}(l_b)``.
        eq: Int rows ``(j_a, l_a, j_b, l_b)``: ``t_{j_a}(l_a) = t_{j_b}(l_b)``.
        gap: Minimum separation of ``le`` rows [s].
        accel_weight: Weight ``w_a`` of the acceleration cost [s^4/m^2].
        dim_weights: Per-dimension weights ``(d,)`` of the squared acceleration norm, or
            ``None`` for all ones.
        tau_min: Lower bound of every time delta [s], ``> 0``.
        tau_max: Upper bound of every time delta [s].
        tau_init: Optional warm start, per agent ``(N_j,)`` [s].
        v_max: Optional per-dimension velocity limits ``(d,)``, ``> 0`` [m/s, rad/s], for
            backends that respect kinematic limits (not part of ``structure_key``).
        a_max: Optional per-dimension acceleration limits ``(d,)``, ``> 0``
            [m/s^2, rad/s^2] (not part of ``structure_key``).
    """

    points: tuple[np.ndarray, ...]
    v0: tuple[np.ndarray, ...]
    stops: tuple[np.ndarray, ...]
    le: np.ndarray
    eq: np.ndarray
    gap: float = 0.0
    accel_weight: float = 1.0
    dim_weights: np.ndarray | None = None
    tau_min: float = 0.05
    tau_max: float = 30.0
    tau_init: tuple[np.ndarray, ...] | None = None
    v_max: np.ndarray | None = None
    a_max: np.ndarray | None = None

    def __post_init__(self) -> None:
        """Normalise the fields to read-only arrays and validate them.

        Raises:
            TimingProblemError: On inconsistent shapes, bad indices or bad bounds.
        """
        points = tuple(_frozen(np.array(p, dtype=float, ndmin=2)) for p in self.points)
        if not points:
            raise TimingProblemError("a timing problem needs at least one agent")
        dim = points[0].shape[1]
        for j, p in enumerate(points):
            if p.ndim != 2 or p.shape[0] < 1 or p.shape[1] != dim:
                raise TimingProblemError(f"points[{j}] must have shape (N_j + 1, {dim})")
        sizes = [p.shape[0] - 1 for p in points]
        if len(self.v0) != len(points) or len(self.stops) != len(points):
            raise TimingProblemError("points, v0 and stops need one entry per agent")
        v0 = tuple(_frozen(np.array(v, dtype=float).reshape(-1)) for v in self.v0)
        for j, v in enumerate(v0):
            if v.shape != (dim,):
                raise TimingProblemError(f"v0[{j}] must have shape ({dim},), got {v.shape}")
        stops = tuple(_frozen(np.array(s, dtype=bool).reshape(-1)) for s in self.stops)
        for j, s in enumerate(stops):
            if s.shape != (sizes[j],):
                raise TimingProblemError(f"stops[{j}] must have shape ({sizes[j]},)")
        le = _frozen(_rows(self.le, "le"))
        eq = _frozen(_rows(self.eq, "eq"))
        for name, rows in (("le", le), ("eq", eq)):
            for r, (ja, la, jb, lb) in enumerate(rows):
                for j, lvl in ((ja, la), (jb, lb)):
                    if not (0 <= j < len(points) and 0 <= lvl < sizes[j]):
                        raise TimingProblemError(
                            f"{name}[{r}] names waypoint {lvl} of agent {j}, which does not exist"
                        )
        if not (0.0 < self.tau_min <= self.tau_max) or not np.isfinite(self.tau_max):
            raise TimingProblemError(
                f"need 0 < tau_min <= tau_max < inf, got {self.tau_min}, {self.tau_max}"
            )
        if not (np.isfinite(self.gap) and self.gap >= 0.0):
            raise TimingProblemError(f"gap must be finite and >= 0, got {self.gap}")
        if not (np.isfinite(self.accel_weight) and self.accel_weight >= 0.0):
            raise TimingProblemError(f"accel_weight must be >= 0, got {self.accel_weight}")
        weights = None
        if self.dim_weights is not None:
            weights = _frozen(np.array(self.dim_weights, dtype=float).reshape(-1))
            if weights.shape != (dim,) or not np.all(np.isfinite(weights) & (weights >= 0.0)):
                raise TimingProblemError(f"dim_weights must be ({dim},) finite and >= 0")
        tau_init = None
        if self.tau_init is not None:
            tau_init = tuple(_frozen(np.array(t, dtype=float).reshape(-1)) for t in self.tau_init)
        limits: dict[str, np.ndarray | None] = {}
        for name in ("v_max", "a_max"):
            value = getattr(self, name)
            if value is None:
                limits[name] = None
                continue
            arr = _frozen(np.array(value, dtype=float).reshape(-1))
            if arr.shape != (dim,) or not np.all(np.isfinite(arr) & (arr > 0.0)):
                raise TimingProblemError(f"{name} must be ({dim},) finite and > 0")
            limits[name] = arr
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "v0", v0)
        object.__setattr__(self, "stops", stops)
        object.__setattr__(self, "le", le)
        object.__setattr__(self, "eq", eq)
        object.__setattr__(self, "gap", float(self.gap))
        object.__setattr__(self, "accel_weight", float(self.accel_weight))
        object.__setattr__(self, "dim_weights", weights)
        object.__setattr__(self, "tau_min", float(self.tau_min))
        object.__setattr__(self, "tau_max", float(self.tau_max))
        object.__setattr__(self, "tau_init", tau_init)
        object.__setattr__(self, "v_max", limits["v_max"])
        object.__setattr__(self, "a_max", limits["a_max"])

    @property
    def num_agents(self) -> int:
        """Number of agents ``M``."""
        return len(self.points)

    @property
    def dim(self) -> int:
        """Configuration dimension ``d``."""
        return int(self.points[0].shape[1])

    @property
    def sizes(self) -> tuple[int, ...]:
        """Number of waypoints ``N_j`` per agent."""
        return tuple(int(p.shape[0]) - 1 for p in self.points)

    @property
    def num_taus(self) -> int:
        """Length ``sum_j N_j`` of the stacked tau vector."""
        return sum(self.sizes)

    @property
    def offsets(self) -> np.ndarray:
        """Start index of each agent's taus in the stacked vector, shape ``(M + 1,)``."""
        return np.concatenate(([0], np.cumsum(self.sizes, dtype=int))).astype(int)

    @property
    def weights(self) -> np.ndarray:
        """Effective per-axis weights ``accel_weight * dim_weights`` ``(d,)``."""
        base = np.ones(self.dim) if self.dim_weights is None else self.dim_weights
        return self.accel_weight * base

    @cached_property
    def structure_key(self) -> tuple[object, ...]:
        """Hashable key of the problem's structure: ``d``, the ``N_j``, le/eq rows, stops."""
        return (
            self.dim,
            self.sizes,
            tuple(map(tuple, self.le.tolist())),
            tuple(map(tuple, self.eq.tolist())),
            tuple(tuple(s.tolist()) for s in self.stops),
        )

    @cached_property
    def model(self) -> TimingModel:
        """The (cached) vectorised evaluator of this problem."""
        return TimingModel(self)


def stack_taus(problem: TimingProblem, taus: Sequence[np.ndarray] | np.ndarray) -> np.ndarray:
    """Stack per-agent taus into one vector (a 1-D array is checked and returned as a copy).

    Args:
        problem: The timing problem (gives the ``N_j``).
        taus: Per agent ``(N_j,)`` arrays, or an already stacked ``(sum_j N_j,)`` array [s].

    Returns:
        The stacked taus ``(sum_j N_j,)`` [s].

    Raises:
        TimingProblemError: On a shape mismatch.
    """
    if isinstance(taus, np.ndarray):
        x = np.array(taus, dtype=float)
        if x.shape != (problem.num_taus,):
            raise TimingProblemError(
                f"stacked taus must have shape ({problem.num_taus},), got {x.shape}"
            )
        return x
    if len(taus) != problem.num_agents:
        raise TimingProblemError(f"need taus for {problem.num_agents} agents, got {len(taus)}")
    parts = [np.asarray(t, dtype=float).reshape(-1) for t in taus]
    for j, (part, n) in enumerate(zip(parts, problem.sizes, strict=True)):
        if part.shape != (n,):
            raise TimingProblemError(f"taus[{j}] must have shape ({n},), got {part.shape}")
    return np.concatenate(parts) if parts else np.zeros(0)


def unstack_taus(problem: TimingProblem, x: np.ndarray) -> list[np.ndarray]:
    """Split stacked taus into per-agent arrays.

    Args:
        problem: The timing problem (gives the ``N_j``).
        x: Stacked taus ``(sum_j N_j,)`` [s].

    Returns:
        Per agent a copy of its taus ``(N_j,)`` [s].
    """
    x = stack_taus(problem, np.asarray(x, dtype=float))
    off = problem.offsets
    return [x[off[j] : off[j + 1]].copy() for j in range(problem.num_agents)]


def arrival_matrix(problem: TimingProblem) -> np.ndarray:
    """The matrix ``T`` with ``(T x)[k] = t_j(l)`` for the stacked index ``k`` of ``(j, l)``.

    Args:
        problem: The timing problem.

    Returns:
        Block lower-triangular ones, shape ``(n, n)`` with ``n = sum_j N_j``.
    """
    n = problem.num_taus
    mat = np.zeros((n, n))
    off = problem.offsets
    for j in range(problem.num_agents):
        a, b = off[j], off[j + 1]
        mat[a:b, a:b] = np.tril(np.ones((b - a, b - a)))
    return mat


def constraint_matrices(
    problem: TimingProblem,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Linear rows of the le/eq constraints on the stacked taus ``x``.

    Args:
        problem: The timing problem.

    Returns:
        ``(A_le, b_le, A_eq, b_eq)`` with ``A_le x <= b_le`` (``b_le = -gap``) and
        ``A_eq x = b_eq`` (``b_eq = 0``); ``A_le`` is ``(n_le, n)``, ``A_eq`` is ``(n_eq, n)``.
        The tau bounds are not included.
    """
    arrival = arrival_matrix(problem)
    off = problem.offsets

    def rows(pairs: np.ndarray) -> np.ndarray:
        if pairs.shape[0] == 0:
            return np.zeros((0, problem.num_taus))
        ka = off[pairs[:, 0]] + pairs[:, 1]
        kb = off[pairs[:, 2]] + pairs[:, 3]
        return arrival[ka] - arrival[kb]

    a_le = rows(problem.le)
    a_eq = rows(problem.eq)
    return a_le, np.full(a_le.shape[0], -problem.gap), a_eq, np.zeros(a_eq.shape[0])


def constraint_violation(problem: TimingProblem, x: np.ndarray) -> float:
    """Largest violation of the bounds, le and eq rows at the stacked taus ``x``.

    Args:
        problem: The timing problem.
        x: Stacked taus ``(sum_j N_j,)`` [s].

    Returns:
        ``max(0, bound, le, |eq|)`` violation [s].
    """
    x = stack_taus(problem, np.asarray(x, dtype=float))
    a_le, b_le, a_eq, b_eq = constraint_matrices(problem)
    parts = [
        np.zeros(1),
        problem.tau_min - x,
        x - problem.tau_max,
        a_le @ x - b_le,
        np.abs(a_eq @ x - b_eq),
    ]
    return float(np.max(np.concatenate(parts)))


# -- one segment in closed form ------------------------------------------------------------


def rest_to_rest_duration(length_sq: _Real, accel_weight: float = 1.0) -> _Real:
    """Optimal duration of a segment that starts and ends at rest.

    With both end velocities zero the segment's part of ``J`` is
    ``tau + 12 accel_weight length_sq / tau^3``, minimised at
    ``tau* = (36 accel_weight length_sq)^(1/4)``, evaluated exactly as
    ``(36.0 * accel_weight * length_sq) ** 0.25``. Scalars work as well as arrays.

    Args:
        length_sq: Squared segment length ``|dx|^2`` [m^2]; or the weighted square
            ``sum_k weights_k dx_k^2`` [s^4] with the weights already applied, as in
            :attr:`TimingModel.length_sq`, and then ``accel_weight = 1``.
        accel_weight: Weight ``w_a`` of the acceleration cost [s^4/m^2] (``1`` [1] when
            ``length_sq`` is weighted already).

    Returns:
        ``tau*`` of the same shape as ``length_sq`` [s].
    """
    return (36.0 * accel_weight * length_sq) ** 0.25


def segment_tau_derivatives(
    tau: np.ndarray, a: np.ndarray, b: np.ndarray, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """First and second ``tau``-derivatives of ``tau + c`` per segment at fixed velocities.

    With the weighted sums ``a = sum_k w_k dx_k^2`` [s^4],
    ``b = sum_k w_k dx_k (v0_k + v1_k)`` [s^3] and
    ``q = sum_k w_k (v0_k^2 + v0_k v1_k + v1_k^2)`` [s^2] (``w`` the effective weights, ``v0`` /
    ``v1`` the start / end velocity), the cost is ``c = 12 a / tau^3 - 12 b / tau^2 + 4 q / tau``
    [s] and

    ``d(tau + c)/dtau = 1 - 36 a / tau^4 + 24 b / tau^3 - 4 q / tau^2`` [1],
    ``d^2 c / dtau^2 = 144 a / tau^5 - 72 b / tau^4 + 8 q / tau^3`` [1/s].

    Args:
        tau: Segment durations ``(n,)`` [s], ``> 0``.
        a: ``(n,)`` weighted squared lengths [s^4].
        b: ``(n,)`` weighted displacement-velocity products [s^3].
        q: ``(n,)`` weighted velocity quadratic forms [s^2].

    Returns:
        ``(gradient, curvature)``, both ``(n,)``.
    """
    inv = 1.0 / tau
    inv2 = inv * inv
    inv3 = inv2 * inv
    grad = 1.0 - 36.0 * a * inv3 * inv + 24.0 * b * inv3 - 4.0 * q * inv2
    curv = 144.0 * a * inv3 * inv2 - 72.0 * b * inv3 * inv + 8.0 * q * inv3
    return grad, curv


def segment_mixed_derivatives(
    tau: np.ndarray, dx: np.ndarray, v0: np.ndarray, v1: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Unweighted mixed derivatives ``d^2 c / (dv dtau)`` of each segment, per axis.

    Per axis ``k`` (weight ``w_k`` left out) the cost is
    ``c_k = 12 dx_k^2 / tau^3 - 12 dx_k (v0_k + v1_k) / tau^2 + 4 q_k / tau`` with
    ``q_k = v0_k^2 + v0_k v1_k + v1_k^2``, so

    ``d^2 c_k / (dv0_k dtau) = 24 dx_k / tau^3 - 4 (2 v0_k + v1_k) / tau^2``,
    ``d^2 c_k / (dv1_k dtau) = 24 dx_k / tau^3 - 4 (v0_k + 2 v1_k) / tau^2``.

    Args:
        tau: Segment durations ``(n,)`` [s], ``> 0``.
        dx: Displacements ``(n, d)`` [m, rad].
        v0: Start velocities ``(n, d)`` [m/s, rad/s].
        v1: End velocities ``(n, d)`` [m/s, rad/s].

    Returns:
        ``(d^2 c / dv0 dtau, d^2 c / dv1 dtau)``, both ``(n, d)`` [m/s^3, rad/s^3].
    """
    inv = 1.0 / tau
    inv2 = inv * inv
    inv3 = inv2 * inv
    dx_term = 24.0 * dx * inv3[:, None]
    vsum = v0 + v1
    four_inv2 = (4.0 * inv2)[:, None]
    return dx_term - four_inv2 * (v0 + vsum), dx_term - four_inv2 * (v1 + vsum)


class TimingModel:
    """Vectorised exact evaluation of ``f(tau) = min_V J(tau, V)`` for one problem.

    The velocity nodes of all agents are concatenated into one chain of
    ``n_nodes = sum_j (N_j + 1)`` nodes; segment ``s`` joins nodes ``left[s]`` and
    ``left[s] + 1``. Fixed nodes (start, stops, end) get identity rows, so the normal
    equations of the free velocities form one symmetric positive definite tridiagonal
    system (shared by all axes), solved by LAPACK ``dptsv``.

    Attributes:
        problem: The problem this model evaluates.
        n: Number of stacked taus ``sum_j N_j``.
        weights: Effective per-axis weights ``accel_weight * dim_weights`` ``(d,)``.
        dx: Per stacked segment, the displacement ``(n, d)`` [m, rad].
        length_sq: Per stacked segment, the weighted squared length
            ``sum_k weights_k dx_k^2`` ``(n,)`` [s^4];
            :func:`rest_to_rest_duration` of it is the segment's rest-to-rest optimum [s].
        left: Per stacked segment, the index of its start node in the node chain.
        fixed: Per node, whether its velocity is fixed (start, stops, end).
        fixed_values: Per node, the fixed velocity (``v0`` at agent starts, else 0).
    """

    def __init__(self, problem: TimingProblem) -> None:
        """Precompute the flat segment/node layout of ``problem``.

        Args:
            problem: The timing problem.
        """
        self.problem = problem
        sizes = problem.sizes
        self.n = int(sum(sizes))
        self.dim = problem.dim
        self.weights = problem.weights
        node_off = np.concatenate(([0], np.cumsum([s + 1 for s in sizes]))).astype(int)
        self.node_offsets = node_off
        self.n_nodes = int(node_off[-1])
        self.left = np.concatenate(
            [node_off[j] + np.arange(sizes[j]) for j in range(len(sizes))] + [np.zeros(0, int)]
        ).astype(int)
        self.right = self.left + 1
        self.dx = (
            np.concatenate([np.diff(p, axis=0) for p in problem.points])
            if self.n
            else np.zeros((0, self.dim))
        )
        fixed = np.zeros(self.n_nodes, dtype=bool)
        fixed_values = np.zeros((self.n_nodes, self.dim))
        for j, n_j in enumerate(sizes):
            first = node_off[j]
            fixed[first] = True
            fixed_values[first] = problem.v0[j]
            fixed[first + n_j] = True
            fixed[first + 1 : first + 1 + n_j] |= problem.stops[j]
        self.fixed = fixed
        self.free = ~fixed
        self.fixed_values = fixed_values
        # Linear maps assembling the normal equations from per-segment terms (tiny matmuls):
        # diag = 8 * diag_map @ (1 / tau) + fixed, off = 4 * off_map @ (1 / tau),
        # rhs = rhs_map @ (12 dx / tau^2) - rhs_map @ (4 / tau * neighbour fixed velocity).
        n_seg, seg = self.n, np.arange(self.n)
        incidence = np.zeros((self.n_nodes, n_seg))
        incidence[self.left, seg] = 1.0
        incidence[self.right, seg] = 1.0
        incidence[fixed] = 0.0
        self._rhs_map = incidence
        self._diag_map = 8.0 * incidence
        off_map = np.zeros((max(self.n_nodes - 1, 0), n_seg))
        off_map[self.left, seg] = 4.0 * (self.free[self.left] & self.free[self.right])
        self._off_map = off_map
        self._diag_fixed = fixed.astype(float)
        # Velocity of the fixed neighbour across each segment, as seen by its free end.
        neighbour = np.where(fixed[self.left][:, None], fixed_values[self.left], 0.0)
        neighbour = neighbour + np.where(fixed[self.right][:, None], fixed_values[self.right], 0.0)
        self._dx12 = 12.0 * self.dx
        self._neighbour4 = 4.0 * neighbour
        self._rhs_fixed = np.where(fixed[:, None], fixed_values, 0.0)
        self.length_sq = (self.dx**2) @ self.weights
        self._wdx = self.dx * self.weights
        self._seg = seg

    # -- velocities -----------------------------------------------------------------------

    def _system(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Diagonal, off-diagonal and right-hand side of the velocity normal equations."""
        inv = 1.0 / tau
        diag = self._diag_map @ inv + self._diag_fixed
        off = self._off_map @ inv
        seg_rhs = self._dx12 * (inv * inv)[:, None] - self._neighbour4 * inv[:, None]
        rhs = self._rhs_map @ seg_rhs + self._rhs_fixed
        return diag, off, rhs

    def _solve(self, diag: np.ndarray, off: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """Solve the SPD tridiagonal system for all right-hand-side columns."""
        if self.n_nodes == 1:
            return rhs / diag[0]
        _, _, sol, info = lapack.dptsv(diag, off, rhs)
        if info != 0:
            raise np.linalg.LinAlgError(f"dptsv failed with info={info}")
        return sol

    def velocities(self, x: np.ndarray) -> np.ndarray:
        """Optimal node velocities for the stacked taus ``x``.

        Args:
            x: Stacked taus ``(n,)``, all ``> 0`` [s].

        Returns:
            Velocities of all nodes ``(n_nodes, d)`` [m/s, rad/s].
        """
        if self.n == 0:
            return self.fixed_values.copy()
        diag, off, rhs = self._system(x)
        return self._solve(diag, off, rhs)

    def split_velocities(self, vel: np.ndarray) -> list[np.ndarray]:
        """Split node velocities ``(n_nodes, d)`` into per-agent ``(N_j + 1, d)`` arrays."""
        off = self.node_offsets
        return [vel[off[j] : off[j + 1]].copy() for j in range(len(off) - 1)]

    # -- objective ------------------------------------------------------------------------

    def acceleration_costs(self, x: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """Per-segment cost ``sum_k w_k (12 m_k^2 / tau^3 + dv_k^2 / tau)`` (weights included).

        Args:
            x: Stacked taus ``(n,)`` [s].
            vel: Node velocities ``(n_nodes, d)`` [m/s].

        Returns:
            ``(n,)`` weighted costs (``accel_weight`` and ``dim_weights`` applied).
        """
        v0, v1 = vel[self.left], vel[self.right]
        tau = x[:, None]
        m = self.dx - 0.5 * tau * (v0 + v1)
        dv = v1 - v0
        return (12.0 * m**2 / tau**3 + dv**2 / tau) @ self.weights

    def objective(self, x: np.ndarray) -> float:
        """``f(x) = min_V J(x, V)``.

        Args:
            x: Stacked taus ``(n,)``, all ``> 0`` [s].

        Returns:
            The objective value.
        """
        if self.n == 0:
            return 0.0
        vel = self.velocities(x)
        return float(np.sum(x) + np.sum(self.acceleration_costs(x, vel)))

    def objective_gradient(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """``f(x)`` and its exact gradient ``df/dx = dJ/dtau`` at the optimal ``V``.

        Args:
            x: Stacked taus ``(n,)``, all ``> 0`` [s].

        Returns:
            ``(f, grad)`` with ``grad`` of shape ``(n,)``.
        """
        if self.n == 0:
            return 0.0, np.zeros(0)
        vel = self.velocities(x)
        value, grad, _ = self._terms(x, vel, hessian=False)
        return value, grad

    def objective_gradient_hessian(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """``f(x)``, its exact gradient and exact Hessian.

        ``d^2 f / dtau^2 = J_tautau - J_tauV J_VV^{-1} J_Vtau`` at the optimal ``V``.

        Args:
            x: Stacked taus ``(n,)``, all ``> 0`` [s].

        Returns:
            ``(f, grad, hess)`` with shapes ``()``, ``(n,)``, ``(n, n)``.
        """
        if self.n == 0:
            return 0.0, np.zeros(0), np.zeros((0, 0))
        diag, off, rhs = self._system(x)
        vel = self._solve(diag, off, rhs)
        value, grad, cross = self._terms(x, vel, hessian=True)
        assert cross is not None
        j_tt, b_mat = cross
        # b_mat: (n_nodes, d, n) mixed second derivatives d^2 c / dV dtau (unweighted).
        sol = self._solve(diag, off, b_mat.reshape(self.n_nodes, -1)).reshape(b_mat.shape)
        weighted = (b_mat * self.weights[None, :, None]).reshape(-1, self.n)
        hess = np.diag(j_tt) - weighted.T @ sol.reshape(-1, self.n)
        return value, grad, 0.5 * (hess + hess.T)

    def _terms(
        self, x: np.ndarray, vel: np.ndarray, *, hessian: bool
    ) -> tuple[float, np.ndarray, tuple[np.ndarray, np.ndarray] | None]:
        """Objective, gradient and (optionally) the pieces of the Hessian.

        Per segment, with weighted sums ``a = sum_k w_k dx_k^2``,
        ``b = sum_k w_k dx_k (v0_k + v1_k)`` and ``q = sum_k w_k (v0^2 + v0 v1 + v1^2)_k``:
        ``c = 12 a / tau^3 - 12 b / tau^2 + 4 q / tau``, differentiated in ``tau``.
        """
        inv = 1.0 / x
        inv2 = inv * inv
        inv3 = inv2 * inv
        v0, v1 = vel[self.left], vel[self.right]
        vsum = v0 + v1
        quad = v0 * v0 + v0 * v1 + v1 * v1
        w = self.weights
        a = self.length_sq
        b = np.sum(self._wdx * vsum, axis=1)
        q = quad @ w
        # Objective in the cancellation-free form 12 |m|^2 / tau^3 + |dv|^2 / tau.
        m = self.dx - 0.5 * x[:, None] * vsum
        dv = v1 - v0
        cost = (12.0 * m * m) @ w * inv3 + (dv * dv) @ w * inv
        value = float(np.sum(x) + np.sum(cost))
        grad, j_tt = segment_tau_derivatives(x, a, b, q)
        if not hessian:
            return value, grad, None
        c_t0, c_t1 = segment_mixed_derivatives(x, self.dx, v0, v1)
        b_mat = np.zeros((self.n_nodes, self.dim, self.n))
        b_mat[self.left, :, self._seg] = c_t0
        b_mat[self.right, :, self._seg] = c_t1
        b_mat[self.fixed] = 0.0
        return value, grad, (j_tt, b_mat)


def timing_model(problem: TimingProblem) -> TimingModel:
    """The cached :class:`TimingModel` of ``problem``."""
    return problem.model


def _checked(problem: TimingProblem, taus: Sequence[np.ndarray] | np.ndarray) -> np.ndarray:
    """Stack ``taus`` and check that they are finite and positive."""
    x = stack_taus(problem, taus)
    if not (np.all(np.isfinite(x)) and np.all(x > 0.0)):
        raise TimingProblemError("taus must be finite and > 0")
    return x


def optimal_velocities(
    problem: TimingProblem, taus: Sequence[np.ndarray] | np.ndarray
) -> tuple[list[np.ndarray], float]:
    """Exact minimiser of ``J(tau, V)`` over the free velocities for fixed taus.

    Args:
        problem: The timing problem.
        taus: Per agent ``(N_j,)`` arrays or the stacked ``(sum_j N_j,)`` vector [s].

    Returns:
        ``(velocities, cost)``: per agent ``V_j`` of shape ``(N_j + 1, d)`` [m/s, rad/s] and
        the total acceleration cost ``sum_j sum_i c_j(i)`` *without* ``accel_weight`` (but
        with ``dim_weights``) [m^2/s^3], so that ``J = sum tau + accel_weight * cost``.

    Raises:
        TimingProblemError: On badly shaped or non-positive taus.
    """
    x = _checked(problem, taus)
    model = problem.model
    vel = model.velocities(x)
    if model.n == 0:
        return model.split_velocities(vel), 0.0
    base = np.ones(problem.dim) if problem.dim_weights is None else problem.dim_weights
    v0, v1 = vel[model.left], vel[model.right]
    tau = x[:, None]
    m = model.dx - 0.5 * tau * (v0 + v1)
    cost = float(np.sum((12.0 * m**2 / tau**3 + (v1 - v0) ** 2 / tau) @ base))
    return model.split_velocities(vel), cost


def total_objective(
    problem: TimingProblem,
    taus: Sequence[np.ndarray] | np.ndarray,
    velocities: Sequence[np.ndarray],
) -> float:
    """``J(tau, V)`` for given taus and per-agent velocities (no optimisation).

    Args:
        problem: The timing problem.
        taus: Per agent ``(N_j,)`` arrays or the stacked vector [s].
        velocities: Per agent ``(N_j + 1, d)`` velocities [m/s, rad/s].

    Returns:
        ``sum tau + accel_weight * sum c``.
    """
    x = _checked(problem, taus)
    model = problem.model
    if model.n == 0:
        return 0.0
    vel = np.concatenate([np.asarray(v, dtype=float).reshape(-1, problem.dim) for v in velocities])
    if vel.shape != (model.n_nodes, problem.dim):
        raise TimingProblemError(f"velocities must stack to ({model.n_nodes}, {problem.dim})")
    return float(np.sum(x) + np.sum(model.acceleration_costs(x, vel)))


def objective_and_gradient(
    problem: TimingProblem, taus: Sequence[np.ndarray] | np.ndarray
) -> tuple[float, np.ndarray]:
    """``f(tau) = min_V J(tau, V)`` and its exact gradient (envelope theorem).

    Args:
        problem: The timing problem.
        taus: Per agent ``(N_j,)`` arrays or the stacked ``(sum_j N_j,)`` vector [s].

    Returns:
        ``(f, grad)``, ``grad`` w.r.t. the stacked taus, shape ``(sum_j N_j,)`` [1].
    """
    return problem.model.objective_gradient(_checked(problem, taus))


def objective_gradient_hessian(
    problem: TimingProblem, taus: Sequence[np.ndarray] | np.ndarray
) -> tuple[float, np.ndarray, np.ndarray]:
    """``f(tau)``, its exact gradient and its exact Hessian w.r.t. the stacked taus.

    Args:
        problem: The timing problem.
        taus: Per agent ``(N_j,)`` arrays or the stacked ``(sum_j N_j,)`` vector [s].

    Returns:
        ``(f, grad, hess)`` of shapes ``()``, ``(n,)``, ``(n, n)``; ``hess`` in [1/s].
    """
    return problem.model.objective_gradient_hessian(_checked(problem, taus))


def solution_quality(problem: TimingProblem, solution: TimingSolution) -> tuple[float, float]:
    """The paper objective and the largest constraint violation of a timing solution.

    The objective is :func:`total_objective` at the solution's taus *and* velocities (no
    re-optimisation of the velocities). The violation is the largest of: the tau bounds,
    the ``le`` rows (with ``gap``) and the ``eq`` rows (:func:`constraint_violation`),
    ``|V_j(0) - v0_j|``, ``|V_j(N_j)|`` (agents with ``N_j > 0``) and ``|V_j(l + 1)|`` at
    every stop ``l`` (max norm per knot).

    Args:
        problem: The timing problem.
        solution: A solution of ``problem`` (any object with ``taus`` and ``velocities``).

    Returns:
        ``(J, violation)``; ``J`` is ``inf`` when some tau is non-finite or ``<= 0`` and the
        violation is ``inf`` when some value is non-finite.

    Raises:
        TimingProblemError: When the taus or velocities have the wrong shapes.
    """
    x = stack_taus(problem, solution.taus)
    velocities = [np.asarray(v, dtype=float) for v in solution.velocities]
    if len(velocities) != problem.num_agents:
        raise TimingProblemError(
            f"need velocities for {problem.num_agents} agents, got {len(velocities)}"
        )
    for j, (v, n_j) in enumerate(zip(velocities, problem.sizes, strict=True)):
        if v.shape != (n_j + 1, problem.dim):
            raise TimingProblemError(
                f"velocities[{j}] must have shape ({n_j + 1}, {problem.dim}), got {v.shape}"
            )
    parts = [0.0]
    for j, v in enumerate(velocities):
        parts.append(float(np.max(np.abs(v[0] - problem.v0[j]))))
        if problem.sizes[j]:
            parts.append(float(np.max(np.abs(v[-1]))))
            at_stops = v[1:][problem.stops[j]]
            parts.append(float(np.max(np.abs(at_stops), initial=0.0)))
    finite = bool(np.all(np.isfinite(x))) and all(np.all(np.isfinite(v)) for v in velocities)
    if not finite:
        return float("inf"), float("inf")
    violation = max(max(parts), constraint_violation(problem, x))
    if not np.all(x > 0.0):
        return float("inf"), violation
    return total_objective(problem, x, velocities), violation

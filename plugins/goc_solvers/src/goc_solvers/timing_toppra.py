"""Timing slot backend: time-optimal path parametrisation (toppra), then synchronisation.

Unlike the ``"paper"`` backends this one does not minimise ``sum tau + w_a * acceleration
cost``; it minimises time under per-dimension velocity and acceleration limits
(``problem.v_max`` / ``problem.a_max``, else the constructor's defaults):

1. Per agent the knots at which it must be at rest (its stops and its last waypoint; also
   both ends of a zero-length segment) cut its waypoints into *stretches*. Each stretch
   becomes one geometric path: a cubic spline (:class:`toppra.SplineInterpolator`)
   through its points, parametrised by cumulative chord length, with natural ends; the
   first stretch leaves ``points[0]`` along ``v0`` when the agent moves.
2. toppra computes the time-optimal path velocity profile of every stretch (leaving at
   ``|v0|``, clipped into the controllable range when ``v0`` itself breaks the limits,
   arriving at rest), on a grid that contains every waypoint. Integrating
   ``dt = 2 ds / (sd_k + sd_{k+1})`` gives each segment's minimum duration ``T_i`` and the
   path velocity ``q'(s) sd`` at each waypoint.
3. A small LP (:func:`scipy.optimize.linprog`, HiGHS) picks the durations
   ``tau >= max(T, tau_min)``, ``tau <= tau_max`` that satisfy the le rows (with
   ``gap``) and the eq rows with the least ``sum tau``. Slowing a segment down keeps it
   within the limits; the velocity of a knot is the path velocity divided by the larger
   stretch factor ``tau_i / T_i`` of its two segments, so waypoint velocities stay within
   ``v_max``. Stops and ends get zero velocity, knot 0 gets ``v0``.

The cubic Hermite spline that the framework draws through the returned taus and knot
velocities is not the toppra profile itself: between the knots it can exceed the limits
(a rest-to-rest Hermite segment peaks at ``1.5 |dx| / tau``). The reported objective is
the paper objective :func:`~goc_framework.planning.problems.timing.total_objective` at the result.

toppra (imported on first construction; it also imports matplotlib) logs every grid pass:
its ``"toppra"`` logger is set to ``CRITICAL``.
"""

from __future__ import annotations

import itertools
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from scipy.optimize import linprog

from goc_framework.errors import PluginError
from goc_framework.interfaces.options import ParameterError, integer_param
from goc_framework.planning.problems.timing import (
    TimingProblem,
    constraint_matrices,
    total_objective,
    unstack_taus,
)
from goc_framework.planning.slots import TimingSolution, TimingSolver

__all__ = ["MISSING_TOPPRA", "ToppraTimingSolver"]

logger = logging.getLogger(__name__)

MISSING_TOPPRA = "timing solver 'toppra' needs toppra: pip install 'goc-solvers[toppra]'"
"""The :class:`~goc_framework.errors.PluginError` message when toppra is not installed."""

_MIN_LENGTH = 1e-9
"""Segments shorter than this (Euclidean, [m/rad]) are treated as standing still."""


def _import_toppra() -> Any:
    """Import toppra on first use and silence its logger.

    Returns:
        The ``toppra`` module.

    Raises:
        PluginError: If toppra is not installed.
    """
    try:
        import toppra
        import toppra.algorithm
        import toppra.constraint
    except ImportError as error:
        raise PluginError(MISSING_TOPPRA) from error
    logging.getLogger("toppra").setLevel(logging.CRITICAL)
    return toppra


def _limits(value: float | Sequence[float], name: str) -> np.ndarray:
    """A default limit as a positive finite 1-D array (a scalar becomes length 1)."""
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if isinstance(value, bool) or arr.size == 0 or not np.all(np.isfinite(arr) & (arr > 0.0)):
        raise ParameterError(name, f" must be a finite number > 0 or a list of them, got {value!r}")
    return arr


class _SolveError(Exception):
    """A solve step failed; the message is the reason (caught inside :meth:`solve`)."""


@dataclass
class _AgentProfile:
    """Time-optimal profile of one agent.

    Attributes:
        min_taus: Minimum duration of each segment ``(N_j,)`` [s].
        velocities: Path velocity at each knot ``(N_j + 1, d)``; row 0 is ``v0``.
        v0_clipped: Whether the start speed had to be reduced into the limits.
    """

    min_taus: np.ndarray
    velocities: np.ndarray
    v0_clipped: bool


class ToppraTimingSolver(TimingSolver):
    """Timing backend: per-agent time-optimal parametrisation + LP synchronisation.

    Attributes:
        v_max: Default velocity limits when the problem has none [m/s, rad/s].
        a_max: Default acceleration limits when the problem has none [m/s^2, rad/s^2].
        grid_per_segment: toppra grid intervals per segment.
    """

    name = "toppra"
    objective: ClassVar[str] = "time_optimal"

    def __init__(
        self,
        v_max: float | Sequence[float] = (0.5, 0.5, 0.5, 1.5),
        a_max: float | Sequence[float] = (2.5, 2.5, 2.5, 8.0),
        grid_per_segment: int = 50,
    ) -> None:
        """Configure the solver.

        Args:
            v_max: Default per-dimension velocity limits (a scalar applies to every
                dimension) used when ``problem.v_max`` is ``None`` [m/s, rad/s].
            a_max: Default per-dimension acceleration limits, as ``v_max``
                [m/s^2, rad/s^2].
            grid_per_segment: Grid intervals of the toppra discretisation per segment.

        Raises:
            PluginError: If toppra is not installed.
            ConfigError: On non-positive limits or a grid of less than 2 intervals.
        """
        self.v_max = _limits(v_max, "v_max")
        self.a_max = _limits(a_max, "a_max")
        self.grid_per_segment = integer_param("grid_per_segment", grid_per_segment, low=2)
        self._toppra = _import_toppra()

    # -- public ---------------------------------------------------------------------------

    def solve(self, problem: TimingProblem) -> TimingSolution:
        """Time-optimal, synchronised taus and knot velocities (never raises on failure).

        Args:
            problem: The timing problem (``tau_init`` is not used: the result does not
                depend on a start).

        Returns:
            The solution; ``success=False`` (taus at their minimum durations or
            ``tau_min``) when an agent cannot be parametrised or the rows are infeasible.
        """
        started = time.perf_counter()
        info: dict[str, Any] = {}
        try:
            solution = self._solve(problem, info)
        except _SolveError as exc:
            solution = self._fallback(problem, info, str(exc))
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            logger.warning("toppra timing solve failed: %s", exc)
            solution = self._fallback(problem, info, f"numerical failure: {exc}")
        solution.info["time_s"] = time.perf_counter() - started
        return solution

    # -- internals ------------------------------------------------------------------------

    def _problem_limits(self, problem: TimingProblem) -> tuple[np.ndarray, np.ndarray]:
        """The velocity and acceleration limits ``(d,)`` that apply to ``problem``."""
        out = []
        for given, default, name in (
            (problem.v_max, self.v_max, "v_max"),
            (problem.a_max, self.a_max, "a_max"),
        ):
            if given is not None:
                out.append(np.asarray(given, dtype=float))
            elif default.size == 1:
                out.append(np.full(problem.dim, float(default[0])))
            elif default.size == problem.dim:
                out.append(default.copy())
            else:
                raise _SolveError(
                    f"default {name} has {default.size} entries but the problem has "
                    f"dimension {problem.dim}; set problem.{name} or the solver's {name}"
                )
        return out[0], out[1]

    def _fallback(
        self, problem: TimingProblem, info: dict[str, Any], reason: str
    ) -> TimingSolution:
        """A ``success=False`` solution (minimum durations when known, else ``tau_min``)."""
        logger.info("toppra timing solve failed: %s", reason)
        lo, hi = problem.tau_min, problem.tau_max
        mins = info.get("min_taus")
        if mins is not None:
            taus = [np.clip(np.maximum(t, lo), lo, hi) for t in mins]
        else:
            taus = [np.full(n_j, lo) for n_j in problem.sizes]
        velocities = []
        for j, n_j in enumerate(problem.sizes):
            vel = np.zeros((n_j + 1, problem.dim))
            vel[0] = problem.v0[j]
            velocities.append(vel)
        try:
            objective = total_objective(problem, taus, velocities)
        except (ArithmeticError, ValueError):
            objective = float("nan")
        return TimingSolution(
            success=False,
            taus=taus,
            velocities=velocities,
            objective=objective,
            info={**info, "reason": reason},
        )

    def _solve(self, problem: TimingProblem, info: dict[str, Any]) -> TimingSolution:
        """The solve proper (raises :class:`_SolveError` on failure)."""
        if not all(np.all(np.isfinite(p)) for p in problem.points) or not all(
            np.all(np.isfinite(v)) for v in problem.v0
        ):
            raise _SolveError("non-finite input")
        v_max, a_max = self._problem_limits(problem)
        profiles = [
            self._agent_profile(problem, j, v_max, a_max) for j in range(problem.num_agents)
        ]
        min_taus = [p.min_taus for p in profiles]
        info["min_taus"] = min_taus
        info["v0_clipped"] = [p.v0_clipped for p in profiles]
        x = self._synchronise(problem, np.concatenate([*min_taus, np.zeros(0)]))
        taus = unstack_taus(problem, x)
        velocities = []
        stretch = []
        for j, profile in enumerate(profiles):
            t_min = profile.min_taus
            factor = np.where(t_min > 0.0, taus[j] / np.where(t_min > 0.0, t_min, 1.0), 1.0)
            factor = np.maximum(factor, 1.0)
            vel = profile.velocities.copy()
            if t_min.size > 1:
                knot_factor = np.maximum(factor[:-1], factor[1:])
                vel[1:-1] /= knot_factor[:, None]
                # toppra meets the limits to ~1e-7 (relative): make them exact.
                ratio = np.abs(vel[1:-1]) / v_max
                vel[1:-1] /= np.maximum(np.max(ratio, axis=1), 1.0)[:, None]
            stretch.append(factor)
            velocities.append(vel)
        info.update(
            stretch=stretch,
            total_time=float(np.sum(x)),
            min_total_time=float(sum(float(np.sum(t)) for t in min_taus)),
        )
        return TimingSolution(
            success=True,
            taus=taus,
            velocities=velocities,
            objective=total_objective(problem, taus, velocities) if x.size else 0.0,
            iterations=1,
            info=info,
        )

    def _synchronise(self, problem: TimingProblem, min_x: np.ndarray) -> np.ndarray:
        """Least ``sum tau`` with ``tau >= max(T, tau_min)`` under the le/eq rows (an LP)."""
        n = problem.num_taus
        if n == 0:
            return np.zeros(0)
        lower = np.maximum(min_x, problem.tau_min)
        if np.any(lower > problem.tau_max):
            raise _SolveError(
                "a segment needs more than tau_max at the velocity/acceleration limits"
            )
        a_le, b_le, a_eq, b_eq = constraint_matrices(problem)
        if a_le.shape[0] == 0 and a_eq.shape[0] == 0:
            return lower
        result = linprog(
            np.ones(n),
            A_ub=a_le if a_le.shape[0] else None,
            b_ub=b_le if a_le.shape[0] else None,
            A_eq=a_eq if a_eq.shape[0] else None,
            b_eq=b_eq if a_eq.shape[0] else None,
            bounds=np.column_stack([lower, np.full(n, problem.tau_max)]),
            method="highs",
        )
        if result.status != 0 or result.x is None:
            raise _SolveError(f"synchronisation LP failed: {result.message}")
        return np.clip(np.asarray(result.x, dtype=float), lower, problem.tau_max)

    def _agent_profile(
        self, problem: TimingProblem, j: int, v_max: np.ndarray, a_max: np.ndarray
    ) -> _AgentProfile:
        """Minimum segment durations and knot path velocities of agent ``j``."""
        points = problem.points[j]
        n_j = points.shape[0] - 1
        dim = problem.dim
        velocities = np.zeros((n_j + 1, dim))
        velocities[0] = problem.v0[j]
        min_taus = np.zeros(n_j)
        if n_j == 0:
            return _AgentProfile(min_taus, velocities, False)
        lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
        still = lengths < _MIN_LENGTH
        rest = np.zeros(n_j + 1, dtype=bool)
        rest[1:] |= problem.stops[j]
        rest[-1] = True
        rest[:-1] |= still
        rest[1:] |= still
        cuts = [0, *[int(k) for k in np.flatnonzero(rest[1:]) + 1]]
        clipped = False
        for start, end in itertools.pairwise(cuts):
            if still[start]:  # a zero-length segment: no motion, no time
                continue
            v_start = problem.v0[j] if start == 0 else np.zeros(dim)
            seg_taus, knot_vel, was_clipped = self._stretch(
                points[start : end + 1], v_start, v_max, a_max
            )
            clipped |= was_clipped
            min_taus[start:end] = seg_taus
            velocities[start + 1 : end] = knot_vel
        return _AgentProfile(min_taus, velocities, clipped)

    def _stretch(
        self,
        points: np.ndarray,
        v_start: np.ndarray,
        v_max: np.ndarray,
        a_max: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, bool]:
        """Time-optimal profile of one stretch (leaving at ``v_start``, arriving at rest).

        Args:
            points: The stretch's knots ``(m + 1, d)``, consecutive knots distinct.
            v_start: Velocity at the first knot ``(d,)``.
            v_max: Velocity limits ``(d,)``.
            a_max: Acceleration limits ``(d,)``.

        Returns:
            ``(durations (m,), interior knot path velocities (m - 1, d), start clipped)``.

        Raises:
            _SolveError: When toppra cannot parametrise the stretch.
        """
        ta = self._toppra
        ss = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))))
        speed = float(np.linalg.norm(v_start))
        start_bc: Any = (2, np.zeros(points.shape[1]))
        if speed > 0.0:
            start_bc = (1, v_start / speed)
        path = ta.SplineInterpolator(ss, points, bc_type=(start_bc, (2, np.zeros(points.shape[1]))))
        m = self.grid_per_segment
        grid = np.concatenate(
            [np.linspace(ss[i], ss[i + 1], m + 1)[:-1] for i in range(ss.size - 1)] + [ss[-1:]]
        )
        knots = np.arange(ss.size) * m
        instance = ta.algorithm.TOPPRA(
            [
                ta.constraint.JointVelocityConstraint(v_max),
                ta.constraint.JointAccelerationConstraint(a_max),
            ],
            path,
            gridpoints=grid,
            solver_wrapper="seidel",
        )
        _, sd, _, controllable = instance.compute_parameterization(speed, 0.0, return_data=True)
        clipped = False
        if sd is None and speed > 0.0 and not np.any(np.isnan(controllable)):
            # v0 itself breaks the limits (or cannot brake in time): start as fast as allowed.
            lo_sq, hi_sq = float(controllable[0, 0]), float(controllable[0, 1])
            reduced = float(np.sqrt(np.clip(speed**2, lo_sq, hi_sq) * (1.0 - 1e-9)))
            _, sd, _, _ = instance.compute_parameterization(reduced, 0.0, return_data=True)
            clipped = True
        if sd is None or np.any(~np.isfinite(sd)):
            raise _SolveError("toppra could not parametrise a stretch (not controllable)")
        sd = np.maximum(np.asarray(sd, dtype=float), 0.0)
        pair = sd[:-1] + sd[1:]
        if np.any(pair <= 0.0):
            raise _SolveError("toppra profile stands still inside a stretch")
        dt = 2.0 * np.diff(grid) / pair
        t_knots = np.concatenate(([0.0], np.cumsum(dt)))[knots]
        durations = np.diff(t_knots)
        tangents = np.asarray(path(ss[1:-1], 1), dtype=float).reshape(-1, points.shape[1])
        knot_vel = tangents * sd[knots[1:-1]][:, None]
        return durations, knot_vel, clipped

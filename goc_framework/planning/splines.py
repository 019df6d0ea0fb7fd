"""Piecewise cubic Hermite splines and the closed-form acceleration cost of one segment.

A segment of duration ``tau`` [s] from ``x0`` (velocity ``v0``) to ``x1`` (velocity ``v1``)
is, with ``u = s / tau`` for the local time ``s`` in ``[0, tau]``,

``x(s) = h00(u) x0 + h10(u) tau v0 + h01(u) x1 + h11(u) tau v1``

with the Hermite basis ``h00 = 2u^3 - 3u^2 + 1``, ``h10 = u^3 - 2u^2 + u``,
``h01 = -2u^3 + 3u^2`` and ``h11 = u^3 - u^2``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from goc_framework.errors import GocError

__all__ = ["HermiteSpline", "SplineError", "segment_acceleration_cost"]


class SplineError(GocError, ValueError):
    """A spline was given inconsistent shapes or non-positive durations."""


def segment_acceleration_cost(
    dx: np.ndarray,
    tau: float | np.ndarray,
    v0: np.ndarray,
    v1: np.ndarray,
    weights: np.ndarray | None = None,
) -> float | np.ndarray:
    """Integral of the squared acceleration over one cubic Hermite segment, in closed form.

    With ``m = dx - tau (v0 + v1) / 2`` and ``dv = v1 - v0`` the acceleration of the segment
    is affine in time and ``int_0^tau |x''(s)|^2 ds = 12 / tau^3 |m|^2 + 1 / tau |dv|^2``,
    where ``|y|^2 = sum_k weights_k y_k^2`` (all weights 1 when ``weights`` is ``None``).

    The arrays broadcast: ``dx``, ``v0``, ``v1`` of shape ``(..., d)`` and ``tau`` of shape
    ``(...)`` give one cost per leading index.

    Args:
        dx: Displacement ``x1 - x0`` of the segment, shape ``(..., d)`` [m or rad].
        tau: Duration of the segment, shape ``(...)`` or scalar [s], ``> 0``.
        v0: Velocity at the segment start, shape ``(..., d)`` [m/s or rad/s].
        v1: Velocity at the segment end, shape ``(..., d)`` [m/s or rad/s].
        weights: Per-dimension weights ``(d,)`` of the squared norm, or ``None``.

    Returns:
        The cost [m^2/s^3]: a float for a single segment, else an array of shape ``(...)``.
    """
    dx = np.asarray(dx, dtype=float)
    v0 = np.asarray(v0, dtype=float)
    v1 = np.asarray(v1, dtype=float)
    tau_arr = np.asarray(tau, dtype=float)[..., None]
    m = dx - 0.5 * tau_arr * (v0 + v1)
    dv = v1 - v0
    per_axis = 12.0 * m**2 / tau_arr**3 + dv**2 / tau_arr
    if weights is not None:
        per_axis = per_axis * np.asarray(weights, dtype=float)
    cost = np.sum(per_axis, axis=-1)
    return float(cost) if cost.ndim == 0 else cost


class HermiteSpline:
    """A C1 piecewise cubic Hermite spline through ``N + 1`` knots.

    Segment ``i`` goes from ``points[i]`` (velocity ``velocities[i]``) to ``points[i + 1]``
    (velocity ``velocities[i + 1]``) in ``taus[i]`` seconds. Times ``t`` are measured from
    the spline start. Before the start the spline holds ``points[0]`` with ``velocities[0]``;
    from the end on it rests at ``points[-1]`` with zero velocity. With ``N == 0`` it is
    the constant ``points[0]`` with zero velocity.

    Attributes:
        points: Knot positions, shape ``(N + 1, d)`` [m or rad].
        velocities: Knot velocities, shape ``(N + 1, d)`` [m/s or rad/s].
        taus: Segment durations, shape ``(N,)`` [s].
    """

    def __init__(self, points: np.ndarray, velocities: np.ndarray, taus: np.ndarray) -> None:
        """Build the spline.

        Args:
            points: Knot positions, shape ``(N + 1, d)`` [m or rad].
            velocities: Knot velocities, shape ``(N + 1, d)`` [m/s or rad/s].
            taus: Segment durations, shape ``(N,)``, all ``> 0`` [s].

        Raises:
            SplineError: On inconsistent shapes or non-positive / non-finite durations.
        """
        pts = np.array(points, dtype=float, ndmin=2)
        vel = np.array(velocities, dtype=float, ndmin=2)
        tau = np.array(taus, dtype=float).reshape(-1)
        if pts.ndim != 2 or pts.shape[0] < 1:
            raise SplineError(f"points must have shape (N + 1, d), got {pts.shape}")
        if vel.shape != pts.shape:
            raise SplineError(f"velocities shape {vel.shape} != points shape {pts.shape}")
        if tau.shape != (pts.shape[0] - 1,):
            raise SplineError(f"taus must have shape ({pts.shape[0] - 1},), got {tau.shape}")
        if tau.size and not (np.all(np.isfinite(tau)) and np.all(tau > 0.0)):
            raise SplineError(f"taus must be finite and > 0, got {tau}")
        for arr in (pts, vel, tau):
            arr.setflags(write=False)
        self.points = pts
        self.velocities = vel
        self.taus = tau
        knots = np.zeros(tau.size + 1)
        np.cumsum(tau, out=knots[1:])
        knots.setflags(write=False)
        self._knots = knots

    @property
    def dim(self) -> int:
        """Dimension ``d`` of the configuration space."""
        return int(self.points.shape[1])

    @property
    def num_segments(self) -> int:
        """Number of segments ``N``."""
        return int(self.taus.size)

    @property
    def duration(self) -> float:
        """Total duration ``sum_i taus[i]`` [s]."""
        return float(self._knots[-1])

    @property
    def knot_times(self) -> np.ndarray:
        """Cumulative knot times ``(N + 1,)`` starting at 0 [s]."""
        return self._knots

    def _locate(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Segment index, local parameter ``u`` in ``[0, 1]`` and flat times of samples."""
        times = np.asarray(t, dtype=float).reshape(-1)
        seg = np.searchsorted(self._knots, times, side="right") - 1
        seg = np.clip(seg, 0, self.num_segments - 1)
        tau = self.taus[seg]
        u = np.clip((times - self._knots[seg]) / tau, 0.0, 1.0)
        return seg, u, times

    def evaluate(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities at the times ``t``.

        Args:
            t: Sample times, any shape (flattened to ``n`` samples) or a scalar [s].

        Returns:
            ``(positions, velocities)``, each of shape ``(n, d)`` [m, m/s or rad, rad/s].
        """
        times = np.asarray(t, dtype=float).reshape(-1)
        n = times.size
        if self.num_segments == 0:
            return np.repeat(self.points[:1], n, axis=0), np.zeros((n, self.dim))
        seg, u, times = self._locate(times)
        tau = self.taus[seg][:, None]
        u = u[:, None]
        u2 = u * u
        u3 = u2 * u
        p0, p1 = self.points[seg], self.points[seg + 1]
        m0, m1 = tau * self.velocities[seg], tau * self.velocities[seg + 1]
        pos = (
            (2.0 * u3 - 3.0 * u2 + 1.0) * p0
            + (u3 - 2.0 * u2 + u) * m0
            + (3.0 * u2 - 2.0 * u3) * p1
            + (u3 - u2) * m1
        )
        vel = (
            (6.0 * u2 - 6.0 * u) * (p0 - p1)
            + (3.0 * u2 - 4.0 * u + 1.0) * m0
            + (3.0 * u2 - 2.0 * u) * m1
        ) / tau
        before = times <= 0.0
        after = times >= self.duration
        pos[before] = self.points[0]
        vel[before] = self.velocities[0]
        pos[after] = self.points[-1]
        vel[after] = 0.0
        return pos, vel

    def acceleration(self, t: np.ndarray | float) -> np.ndarray:
        """Second time derivative inside the spline (zero before the start and after the end).

        Args:
            t: Sample times, any shape (flattened to ``n`` samples) or a scalar [s].

        Returns:
            Accelerations of shape ``(n, d)`` [m/s^2 or rad/s^2]; at an interior knot the
            value of the segment that starts there.
        """
        times = np.asarray(t, dtype=float).reshape(-1)
        n = times.size
        if self.num_segments == 0:
            return np.zeros((n, self.dim))
        seg, u, times = self._locate(times)
        tau = self.taus[seg][:, None]
        u = u[:, None]
        m0, m1 = tau * self.velocities[seg], tau * self.velocities[seg + 1]
        acc = (
            (12.0 * u - 6.0) * (self.points[seg] - self.points[seg + 1])
            + (6.0 * u - 4.0) * m0
            + (6.0 * u - 2.0) * m1
        ) / tau**2
        acc[(times < 0.0) | (times > self.duration)] = 0.0
        return acc

    def acceleration_cost(self, weights: np.ndarray | None = None) -> float:
        """Closed-form ``int |x''(t)|^2 dt`` over the whole spline (weighted norm).

        Args:
            weights: Per-dimension weights ``(d,)`` of the squared norm, or ``None``.

        Returns:
            The sum of :func:`segment_acceleration_cost` over the segments [m^2/s^3].
        """
        if self.num_segments == 0:
            return 0.0
        costs = segment_acceleration_cost(
            np.diff(self.points, axis=0),
            self.taus,
            self.velocities[:-1],
            self.velocities[1:],
            weights,
        )
        return float(np.sum(costs))


def at_rest(q: np.ndarray) -> HermiteSpline:
    """The constant spline at ``q`` (a reference that stops an agent where it is)."""
    point = np.asarray(q, float).reshape(1, -1)
    return HermiteSpline(point, np.zeros_like(point), np.zeros(0))


def held_samples(
    spline: HermiteSpline, ts: np.ndarray, t_hold: float
) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities of ``spline`` at ``ts`` [s], frozen from ``t_hold`` on [s]."""
    pos, vel = spline.evaluate(np.minimum(ts, t_hold))
    vel[ts >= t_hold] = 0.0
    return pos, vel


def horizon_reference(
    splines: Sequence[HermiteSpline], hold: Sequence[float], steps: int, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """The horizon's reference: every spline at ``t_k = k dt``, ``k = 1..H``, held from ``hold``.

    Returns:
        ``(ref_pos, ref_vel)``, each ``(H, M, d)`` [m, rad; m/s, rad/s].
    """
    ts = dt * np.arange(1, steps + 1)
    samples = [held_samples(s, ts, t_hold) for s, t_hold in zip(splines, hold, strict=True)]
    return np.stack([p for p, _ in samples], axis=1), np.stack([v for _, v in samples], axis=1)

"""Tests of the cubic Hermite splines and their closed-form acceleration cost."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from goc_framework.errors import GocError
from goc_framework.planning.splines import HermiteSpline, SplineError, segment_acceleration_cost


def _random_spline(rng: np.random.Generator, n_seg: int, dim: int) -> HermiteSpline:
    points = rng.normal(size=(n_seg + 1, dim))
    velocities = rng.normal(size=(n_seg + 1, dim))
    taus = rng.uniform(0.2, 2.5, size=n_seg)
    return HermiteSpline(points, velocities, taus)


def _quad_cost(spline: HermiteSpline, weights: np.ndarray | None) -> float:
    """Integral of the weighted |x''|^2 by adaptive quadrature, segment by segment."""
    w = np.ones(spline.dim) if weights is None else weights
    total = 0.0
    knots = spline.knot_times
    for i in range(spline.num_segments):
        # Sample strictly inside the segment so the knot convention does not matter.
        a, b = knots[i], knots[i + 1]
        val, _ = quad(
            lambda t: float(np.sum(w * spline.acceleration(t)[0] ** 2)),
            a,
            b,
            epsabs=0.0,
            epsrel=1e-12,
            limit=200,
        )
        total += val
    return total


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("weighted", [False, True])
def test_segment_cost_matches_quadrature(seed: int, weighted: bool) -> None:
    rng = np.random.default_rng(seed)
    dim = 3
    spline = _random_spline(rng, 1, dim)
    weights = rng.uniform(0.1, 3.0, size=dim) if weighted else None
    closed = segment_acceleration_cost(
        spline.points[1] - spline.points[0],
        spline.taus[0],
        spline.velocities[0],
        spline.velocities[1],
        weights,
    )
    assert isinstance(closed, float)
    assert closed == pytest.approx(_quad_cost(spline, weights), rel=1e-10)


def test_segment_cost_matches_dense_trapezoid_of_fd_acceleration() -> None:
    """Independent of ``acceleration()``: second differences of evaluated positions."""
    rng = np.random.default_rng(42)
    spline = _random_spline(rng, 1, 2)
    tau = spline.taus[0]
    t = np.linspace(0.0, tau, 20001)
    h = 1e-4
    inner = np.clip(t, h, tau - h)
    pos_m = spline.evaluate(inner - h)[0]
    pos_0 = spline.evaluate(inner)[0]
    pos_p = spline.evaluate(inner + h)[0]
    acc = (pos_p - 2.0 * pos_0 + pos_m) / h**2
    # The acceleration is affine in time: extrapolate the clipped end samples exactly.
    slope = (acc[-2] - acc[1]) / (inner[-2] - inner[1])
    acc = acc[1] + (t - inner[1])[:, None] * slope
    numeric = np.trapezoid(np.sum(acc**2, axis=1), t)
    closed = segment_acceleration_cost(
        spline.points[1] - spline.points[0], tau, spline.velocities[0], spline.velocities[1]
    )
    assert closed == pytest.approx(numeric, rel=1e-6)


def test_segment_cost_broadcasts() -> None:
    rng = np.random.default_rng(3)
    dx, v0, v1 = rng.normal(size=(3, 5, 2))
    tau = rng.uniform(0.5, 2.0, size=5)
    batch = segment_acceleration_cost(dx, tau, v0, v1)
    assert isinstance(batch, np.ndarray)
    assert batch.shape == (5,)
    single = [segment_acceleration_cost(dx[i], tau[i], v0[i], v1[i]) for i in range(5)]
    np.testing.assert_allclose(batch, single, rtol=1e-14)


@pytest.mark.parametrize("seed", range(4))
def test_spline_total_cost_matches_quadrature(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    spline = _random_spline(rng, 4, 3)
    weights = rng.uniform(0.5, 2.0, size=3)
    assert spline.acceleration_cost(weights) == pytest.approx(
        _quad_cost(spline, weights), rel=1e-10
    )


def test_interpolates_knots() -> None:
    rng = np.random.default_rng(7)
    spline = _random_spline(rng, 5, 4)
    pos, vel = spline.evaluate(spline.knot_times)
    np.testing.assert_allclose(pos, spline.points, atol=1e-12)
    # The last knot is the end: the spline rests there (velocity clamped to zero).
    np.testing.assert_allclose(vel[:-1], spline.velocities[:-1], atol=1e-12)
    np.testing.assert_allclose(vel[-1], 0.0)
    # Approaching the end from inside, the velocity tends to the last knot velocity.
    _, vel_end = spline.evaluate(spline.duration - 1e-10)
    np.testing.assert_allclose(vel_end[0], spline.velocities[-1], atol=1e-8)


def test_continuity_at_knots() -> None:
    rng = np.random.default_rng(8)
    spline = _random_spline(rng, 4, 3)
    inner = spline.knot_times[1:-1]
    eps = 1e-9
    p_lo, v_lo = spline.evaluate(inner - eps)
    p_hi, v_hi = spline.evaluate(inner + eps)
    np.testing.assert_allclose(p_lo, p_hi, atol=1e-7)
    np.testing.assert_allclose(v_lo, v_hi, atol=1e-6)


def test_velocity_is_derivative_of_position() -> None:
    rng = np.random.default_rng(9)
    spline = _random_spline(rng, 3, 2)
    t = np.linspace(0.01, spline.duration - 0.01, 57)
    h = 1e-6
    fd = (spline.evaluate(t + h)[0] - spline.evaluate(t - h)[0]) / (2.0 * h)
    np.testing.assert_allclose(spline.evaluate(t)[1], fd, atol=1e-6)
    fd_acc = (spline.evaluate(t + h)[1] - spline.evaluate(t - h)[1]) / (2.0 * h)
    np.testing.assert_allclose(spline.acceleration(t), fd_acc, atol=1e-5)


def test_clamps_outside_the_spline() -> None:
    rng = np.random.default_rng(10)
    spline = _random_spline(rng, 2, 3)
    pos, vel = spline.evaluate(np.array([-1.0, 0.0, spline.duration, spline.duration + 3.0]))
    np.testing.assert_allclose(pos[0], spline.points[0])
    np.testing.assert_allclose(vel[0], spline.velocities[0])
    np.testing.assert_allclose(pos[1], spline.points[0])
    np.testing.assert_allclose(vel[1], spline.velocities[0])
    np.testing.assert_allclose(pos[2:], np.repeat(spline.points[-1:], 2, axis=0))
    np.testing.assert_allclose(vel[2:], 0.0)


def test_shapes_and_properties() -> None:
    rng = np.random.default_rng(11)
    spline = _random_spline(rng, 3, 4)
    np.testing.assert_allclose(spline.knot_times, np.concatenate(([0.0], np.cumsum(spline.taus))))
    assert spline.duration == pytest.approx(float(np.sum(spline.taus)))
    pos, vel = spline.evaluate(0.3)
    assert pos.shape == (1, 4)
    assert vel.shape == (1, 4)
    pos, vel = spline.evaluate(np.linspace(0.0, 1.0, 12).reshape(3, 4))
    assert pos.shape == (12, 4)
    assert vel.shape == (12, 4)


def test_constant_spline() -> None:
    point = np.array([[1.0, 2.0, 3.0]])
    spline = HermiteSpline(point, np.array([[5.0, 5.0, 5.0]]), np.zeros(0))
    assert spline.duration == 0.0
    np.testing.assert_allclose(spline.knot_times, [0.0])
    pos, vel = spline.evaluate(np.array([-1.0, 0.0, 2.0]))
    np.testing.assert_allclose(pos, np.repeat(point, 3, axis=0))
    np.testing.assert_allclose(vel, 0.0)
    assert spline.acceleration_cost() == 0.0


@pytest.mark.parametrize(
    ("points", "velocities", "taus"),
    [
        (np.zeros((3, 2)), np.zeros((2, 2)), np.ones(2)),
        (np.zeros((3, 2)), np.zeros((3, 2)), np.ones(3)),
        (np.zeros((3, 2)), np.zeros((3, 2)), np.array([1.0, 0.0])),
        (np.zeros((3, 2)), np.zeros((3, 2)), np.array([1.0, np.nan])),
    ],
)
def test_rejects_bad_input(points: np.ndarray, velocities: np.ndarray, taus: np.ndarray) -> None:
    with pytest.raises(SplineError) as info:
        HermiteSpline(points, velocities, taus)
    assert isinstance(info.value, GocError)

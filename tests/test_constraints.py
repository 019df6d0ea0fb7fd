"""Every constraint's analytic Jacobian against central finite differences."""

import numpy as np
import pytest

from goc_framework.model.constraints import (
    Above,
    Apart,
    At,
    Constraint,
    Distance,
    Grasp,
    Height,
    Hold,
    Reach,
    Release,
    Tilt,
)

CASES = [
    Grasp("k", tol=0.01, offset=np.array([0.0, 0.0, 0.02])),
    Hold("k", tol=0.02),
    At("k", "t", offset=np.array([0.1, 0.0, 0.0]), tol=0.01),
    Above("k", "t", height=0.04, tol=0.01),
    Distance("a", "b", min=0.1, max=0.3),
    Distance("a", "b", max=0.3),
    Height("k", min=0.1),
    Tilt("k", min=0.5, max=1.5),
    Apart(min=0.1),
    Reach(base=np.array([0.0, -0.6, 0.0]), reach=0.85),
]


def fd_jacobian(c: Constraint, z: np.ndarray, h: float = 1e-6) -> np.ndarray:
    cols = []
    for i in range(z.size):
        e = np.zeros_like(z)
        e[i] = h
        cols.append((c.value(z + e) - c.value(z - e)) / (2 * h))
    return np.array(cols).T


@pytest.mark.parametrize("c", CASES, ids=lambda c: type(c).__name__ + str(c.rows))
def test_jacobian_matches_finite_differences(c: Constraint) -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        z = rng.normal(size=c.size)
        jac = c.jacobian(z)
        assert jac.shape == (c.rows, c.size)
        np.testing.assert_allclose(jac, fd_jacobian(c, z), atol=1e-6)


def test_release_has_no_rows_and_opens() -> None:
    r = Release("k")
    assert r.rows == 0 and r.gripper == "open" and r.keypoints() == ("k",)
    assert Grasp("k").gripper == "close"


def test_box_constraints_hold_exactly_within_tolerance() -> None:
    c = At("k", "t", tol=0.01)
    inside = np.array([0.005, -0.009, 0.0, 0.0, 0.0, 0.0])
    outside = np.array([0.02, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert c.violation(inside) == 0.0
    assert c.violation(outside) == pytest.approx(0.01)


def test_above_is_at_with_vertical_offset() -> None:
    c = Above("k", "t", height=0.04, tol=0.001)
    z = np.array([1.0, 2.0, 0.06, 1.0, 2.0, 0.02])
    assert c.violation(z) == pytest.approx(0.0)
    assert c.violation(z + np.array([0, 0, 0.01, 0, 0, 0])) == pytest.approx(0.009)


def test_hold_measures_deviation_from_grasp_offset() -> None:
    c = Hold("k", tol=0.02)
    q = np.array([0.0, 0.0, 0.1, 0.0])
    r = np.array([0.0, 0.0, -0.01])
    assert c.violation(np.concatenate([q, q[:3] + r, r])) == 0.0
    moved = np.concatenate([q, q[:3] + r + [0.1, 0, 0], r])
    assert c.violation(moved) == pytest.approx(0.08)

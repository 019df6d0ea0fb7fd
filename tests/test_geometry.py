"""Quaternions (scalar first) to rotation matrices."""

from __future__ import annotations

import numpy as np

from goc_framework.model.geometry import quat_to_matrix


def test_a_quarter_turn_about_z_and_the_identity():
    half = np.pi / 4
    rz = quat_to_matrix(np.array([np.cos(half), 0.0, 0.0, np.sin(half)]))
    np.testing.assert_allclose(rz @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(np.array([2.0, 0.0, 0.0, 0.0])), np.eye(3))


def test_random_quaternions_give_rotations_and_compose_like_them():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b = rng.normal(size=4), rng.normal(size=4)
        ra, rb = quat_to_matrix(a), quat_to_matrix(b)
        np.testing.assert_allclose(ra.T @ ra, np.eye(3), atol=1e-12)
        assert abs(np.linalg.det(ra) - 1.0) < 1e-12
        w1, v1, w2, v2 = a[0], a[1:], b[0], b[1:]  # Hamilton product a * b
        ab = np.array([w1 * w2 - v1 @ v2, *(w1 * v2 + w2 * v1 + np.cross(v1, v2))])
        np.testing.assert_allclose(quat_to_matrix(ab), ra @ rb, atol=1e-12)

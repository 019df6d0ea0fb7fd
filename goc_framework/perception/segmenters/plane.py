"""The table plane, fitted robustly to a camera's back-projected depth (RANSAC).

A plane is ``n . p + d = 0`` with unit normal ``n`` (pointing up, towards the camera that
sees it) and offset ``d`` [m]; the height of a point ``p`` [m] above it is
``n . p + d``. The fit is scikit-image's RANSAC (:func:`skimage.measure.ransac`) over
:class:`PlaneModel`: three points propose a plane, the one with most points within
``tol`` wins, and its inliers are refitted by least squares (the smallest singular vector
of the centred inliers).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from goc_framework.errors import GocError

MIN_POINTS = 50
"""Fewest points that make a plane fit."""


class PlaneModel:
    """A plane ``n . p + d = 0`` in scikit-image's RANSAC model protocol.

    Attributes:
        normal: Unit normal ``n`` ``(3,)``.
        offset: ``d`` [m].
    """

    def __init__(self, normal: np.ndarray | None = None, offset: float = 0.0) -> None:
        self.normal = np.array([0.0, 0.0, 1.0]) if normal is None else np.asarray(normal, float)
        self.offset = float(offset)
        self.ok = normal is not None

    def __bool__(self) -> bool:
        """Whether the estimate succeeded (RANSAC skips failed proposals)."""
        return self.ok

    @classmethod
    def from_estimate(cls, points: np.ndarray) -> PlaneModel:
        """The least-squares plane of ``points`` ``(N >= 3, 3)`` [m] (falsy when degenerate)."""
        centre = points.mean(axis=0)
        _, sing, vt = np.linalg.svd(points - centre, full_matrices=False)
        if len(sing) < 2 or sing[1] < 1e-9:
            return cls()  # collinear or coincident: no plane
        normal = vt[-1] / np.linalg.norm(vt[-1])
        return cls(normal, -float(normal @ centre))

    def residuals(self, points: np.ndarray) -> np.ndarray:
        """Distances [m] of ``points`` ``(N, 3)`` from the plane."""
        return np.abs(points @ self.normal + self.offset)


@dataclasses.dataclass(frozen=True)
class Plane:
    """A fitted plane (module docstring).

    Attributes:
        normal: Unit normal ``n`` ``(3,)``, oriented towards ``up``.
        offset: ``d`` [m].
        inlier_fraction: Share of the fitted points within the fit's tolerance.
    """

    normal: np.ndarray
    offset: float
    inlier_fraction: float

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed heights ``n . p + d`` [m] of ``points`` ``(..., 3)`` above the plane."""
        return points @ self.normal + self.offset


def fit_plane(
    points: np.ndarray,
    tol: float = 0.004,
    up: np.ndarray | None = None,
    max_points: int = 3000,
    trials: int = 200,
    seed: int = 0,
) -> Plane:
    """The dominant plane of ``points`` ``(N, 3)`` [m], robust to outliers (RANSAC).

    Args:
        points: The points [m].
        tol: Largest distance [m] of an inlier from the plane.
        up: The normal is oriented so that ``n . up >= 0`` (default world ``+z``).
        max_points: At most this many points (a seeded subsample) are fitted.
        trials: RANSAC proposals.
        seed: Seed of the subsample and of RANSAC.

    Raises:
        GocError: Fewer than :data:`MIN_POINTS` finite points, or no plane found.
    """
    from skimage.measure import ransac

    pts = np.asarray(points, float)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) < MIN_POINTS:
        raise GocError(
            f"table plane: {len(pts)} depth points, fewer than the {MIN_POINTS} a fit needs"
        )
    rng = np.random.default_rng(seed)
    if len(pts) > max_points:
        pts = pts[rng.choice(len(pts), max_points, replace=False)]
    model: Any
    model, inliers = ransac(
        pts, PlaneModel, min_samples=3, residual_threshold=tol, max_trials=trials, rng=rng
    )
    if model is None or not bool(model) or inliers is None:
        raise GocError(f"table plane: RANSAC found no plane among {len(pts)} depth points")
    normal, offset = model.normal, model.offset
    if normal @ (np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, float)) < 0:
        normal, offset = -normal, -offset
    return Plane(normal, offset, float(np.mean(inliers)))

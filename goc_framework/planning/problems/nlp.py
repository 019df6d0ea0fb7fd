"""Pieces shared by the path-shaped NLPs: GoC-MPC's waypoint problem and ReKep's path problem.

Both problems have a decision vector ``x`` that stacks agent configurations ``(x, y, z,
theta)`` and

- constraint instances (:class:`Term`) whose operands are affine in ``x``: an operand is
  ``x[start : start + dim] + c`` (:class:`OperandMap`) or the constant ``c``; the rows
  ``g(x) <= 0`` of all instances are stacked in order (:func:`stack_values`,
  :func:`stack_jacobian`);
- an objective built from the smoothed length of the segments between consecutive
  configurations ``a`` and ``b``:
  ``cbar(a, b) = sqrt(|S (b - a)|^2 + delta^2) - delta`` [m] with the metric
  ``S = diag(1, 1, 1, s_theta)`` (``s_theta`` [m/rad]) and the smoothing ``delta > 0`` [m]
  (:func:`cbar`, :func:`cbar_gradient`, :func:`cbar_hessian`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from goc_framework.model.constraints import Constraint

__all__ = [
    "OperandMap",
    "Term",
    "cbar",
    "cbar_gradient",
    "cbar_hessian",
    "stack_jacobian",
    "stack_values",
]


@dataclass(frozen=True)
class OperandMap:
    """How one operand of a constraint is read from ``x``: ``value = x[start:start+dim] + c``.

    ``start < 0`` means a constant operand (``value = c``).
    """

    start: int
    dim: int
    c: np.ndarray


@dataclass(frozen=True)
class Term:
    """One constraint instance in the problem: the constraint and where its operands live."""

    constraint: Constraint
    maps: tuple[OperandMap, ...]
    label: str

    def z(self, w: np.ndarray) -> np.ndarray:
        """The stacked operand vector at ``w``."""
        parts = [m.c if m.start < 0 else w[m.start : m.start + m.dim] + m.c for m in self.maps]
        return np.concatenate(parts) if parts else np.zeros(0)

    def jacobian(self, w: np.ndarray, n: int) -> np.ndarray:
        """``d phi / d w`` of this instance's rows at ``w``.

        By the chain rule through the affine operands, ``d phi / d w = (d phi / d z) E``
        where ``E`` scatters each non-constant operand's columns to ``w[start : start + dim]``.

        Args:
            w: The decision vector ``(n,)``.
            n: Its length.

        Returns:
            Shape ``(rows, n)``.
        """
        jz = self.constraint.jacobian(self.z(w))
        jw = np.zeros((jz.shape[0], n))
        col = 0
        for mp in self.maps:
            if mp.start >= 0:
                jw[:, mp.start : mp.start + mp.dim] += jz[:, col : col + mp.dim]
            col += mp.dim
        return jw


def stack_values(terms: Sequence[Term], w: np.ndarray) -> np.ndarray:
    """``g(w)``: every instance's rows ``phi(z(w))``, stacked in order; ``<= 0`` is feasible.

    Args:
        terms: The constraint instances.
        w: The decision vector ``(n,)``.

    Returns:
        Shape ``(m,)`` with ``m`` the total number of rows.
    """
    vals = [t.constraint.value(t.z(w)) for t in terms]
    return np.concatenate(vals) if vals else np.zeros(0)


def stack_jacobian(terms: Sequence[Term], w: np.ndarray, n: int) -> np.ndarray:
    """``dg/dw``: every instance's :meth:`Term.jacobian`, stacked in order (dense).

    Args:
        terms: The constraint instances.
        w: The decision vector ``(n,)``.
        n: Its length.

    Returns:
        Shape ``(m, n)``.
    """
    rows = [t.jacobian(w, n) for t in terms]
    return np.vstack(rows) if rows else np.zeros((0, n))


def cbar(diff: np.ndarray, scale: np.ndarray, delta: float) -> np.ndarray:
    """Smoothed segment length ``cbar = sqrt(|e|^2 + delta^2) - delta`` with ``e = S (b - a)``.

    Args:
        diff: Segment differences ``b - a``, shape ``(..., D)`` [m, m, m, rad].
        scale: The diagonal of ``S``, shape ``(D,)`` ([1] for positions, [m/rad] for tilt).
        delta: Smoothing [m], ``> 0``.

    Returns:
        Shape ``(...)`` [m] (a numpy scalar for one segment).
    """
    e = diff * scale
    return np.sqrt(np.sum(e * e, axis=-1) + delta**2) - delta


def cbar_gradient(diff: np.ndarray, scale: np.ndarray, delta: float) -> np.ndarray:
    """``d cbar / d b = S e / r`` (and ``d cbar / d a = -S e / r``).

    With ``e = S (b - a)`` and ``r = sqrt(|e|^2 + delta^2)`` [m].

    Args:
        diff: Segment differences ``b - a``, shape ``(..., D)`` [m, m, m, rad].
        scale: The diagonal of ``S``, shape ``(D,)``.
        delta: Smoothing [m], ``> 0``.

    Returns:
        Shape ``(..., D)`` ([1] for positions, [m/rad] for tilt).
    """
    e = diff * scale
    r = np.sqrt(np.sum(e * e, axis=-1, keepdims=True) + delta**2)
    return e * scale / r


def cbar_hessian(diff: np.ndarray, scale: np.ndarray, delta: float) -> np.ndarray:
    """``d^2 cbar / d b^2 = S (I / r - e e' / r^3) S``, positive definite for ``delta > 0``.

    With ``e = S (b - a)`` and ``r = sqrt(|e|^2 + delta^2)`` [m]; the blocks in ``a`` are
    the same and the cross block is its negative.

    Args:
        diff: Segment differences ``b - a``, shape ``(..., D)`` [m, m, m, rad].
        scale: The diagonal of ``S``, shape ``(D,)``.
        delta: Smoothing [m], ``> 0``.

    Returns:
        Shape ``(..., D, D)`` [1/m] (scaled by ``S`` on both sides).
    """
    e = diff * scale
    r = np.sqrt(np.sum(e * e, axis=-1) + delta**2)[..., None, None]
    es = e * scale
    return np.diag(scale**2) / r - es[..., :, None] * es[..., None, :] / r**3

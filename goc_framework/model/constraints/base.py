"""Constraints: functions ``phi(z) <= 0`` of named operands, with analytic Jacobians.

A constraint never sees decision variables directly. It names *operands*: keypoints (3-D
points [m]), agent configurations (``q = (x, y, z, theta)``: gripper position [m] and tilt
[rad]) and runtime parameters (e.g. a grasp offset [m]). Whoever evaluates a constraint
(the waypoint problem builder, the cycle's progression check, a world's success check)
stacks the operands' values into one vector ``z`` in operand order; the builder composes
the constraint's Jacobian ``d phi / d z`` with the affine map from its decision variables.
"""

from __future__ import annotations

import itertools
from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property
from typing import ClassVar, Literal

import numpy as np

POINT_DIM = 3
"""Dimension of a keypoint: a 3-D position [m]."""
AGENT_DIM = 4
"""Dimension of an agent configuration ``q = (x, y, z, theta)`` ([m], [m], [m], [rad])."""

OperandKind = Literal["keypoint", "agent", "param"]


@dataclass(frozen=True)
class Operand:
    """One input of a constraint.

    Attributes:
        kind: ``"keypoint"`` (a named 3-D point), ``"agent"`` (the configuration of one of
            the acting agents of the node or edge) or ``"param"`` (a runtime parameter).
        ref: Keypoint name, actor index (as a string, ``"0"`` for the first actor) or
            parameter name.
        dim: Length of the operand's value.
    """

    kind: OperandKind
    ref: str
    dim: int


def keypoint(name: str) -> Operand:
    """A keypoint operand (3-D position [m])."""
    return Operand("keypoint", name, POINT_DIM)


def actor(index: int = 0) -> Operand:
    """An acting agent's configuration operand (``(x, y, z, theta)``)."""
    return Operand("agent", str(index), AGENT_DIM)


def param(name: str, dim: int = POINT_DIM) -> Operand:
    """A runtime parameter operand."""
    return Operand("param", name, dim)


class Constraint(ABC):
    """A vector constraint ``phi(z) <= 0`` with an analytic Jacobian.

    Subclasses set :attr:`operands` and implement :meth:`value` and :meth:`jacobian`.

    Attributes:
        type_name: The ``type:`` of this constraint in task files.
        gripper: Gripper command implied when the node completes: ``"close"``, ``"open"``
            or ``None``.
        operands: The operands, in the order they are stacked into ``z``.
        tol: Tolerance folded into ``phi`` [m or rad].
    """

    type_name: ClassVar[str] = ""
    gripper: ClassVar[str | None] = None
    operands: tuple[Operand, ...] = ()
    tol: float = 0.0

    @cached_property
    def rows(self) -> int:
        """Number of rows of ``phi`` (computed once: constraints do not change shape)."""
        return int(self.value(np.zeros(self.size)).shape[0])

    @property
    def size(self) -> int:
        """Length of the stacked operand vector ``z``."""
        return sum(op.dim for op in self.operands)

    @cached_property
    def _slices(self) -> tuple[slice, ...]:
        ends = np.cumsum([0] + [op.dim for op in self.operands])
        return tuple(slice(int(a), int(b)) for a, b in itertools.pairwise(ends))

    def split(self, z: np.ndarray) -> list[np.ndarray]:
        """Split a stacked operand vector into its operands' values (views)."""
        z = np.asarray(z, dtype=float)
        return [z[s] for s in self._slices]

    @abstractmethod
    def value(self, z: np.ndarray) -> np.ndarray:
        """``phi(z)``, shape ``(rows,)``; ``<= 0`` means satisfied."""

    @abstractmethod
    def jacobian(self, z: np.ndarray) -> np.ndarray:
        """``d phi / d z``, shape ``(rows, size)``."""

    def keypoints(self) -> tuple[str, ...]:
        """Names of the keypoints this constraint reads."""
        return tuple(op.ref for op in self.operands if op.kind == "keypoint")

    def uses_agents(self) -> bool:
        """Whether this constraint reads an agent configuration."""
        return any(op.kind == "agent" for op in self.operands)

    def violation(self, z: np.ndarray) -> float:
        """``max(0, max_i phi_i(z))``: how far the constraint is from satisfied."""
        phi = self.value(z)
        return float(max(0.0, phi.max())) if phi.size else 0.0

    def __repr__(self) -> str:
        refs = ", ".join(f"{op.kind}:{op.ref}" for op in self.operands)
        return f"{type(self).__name__}({refs})"

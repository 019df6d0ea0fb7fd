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
import sys
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, ClassVar, Literal, get_args

import numpy as np

from goc_framework.errors import GocError
from goc_framework.model.yaml_safe import describe

POINT_DIM = 3
"""Dimension of a keypoint: a 3-D position [m]."""
AGENT_DIM = 4
"""Dimension of an agent configuration ``q = (x, y, z, theta)`` ([m], [m], [m], [rad])."""

OperandKind = Literal["keypoint", "agent", "param"]
ArgKind = Literal["keypoint", "number", "positive", "vec3", "actor", "actors"]
ARG_KINDS: tuple[str, ...] = get_args(ArgKind)
"""Every :attr:`Arg.kind` the task file knows how to read."""

MAX_MAGNITUDE = 100.0
"""Largest magnitude of a number in a task file [m or rad]: a length, coordinate, tolerance
or angle beyond it is a typo (a tabletop task spans about a metre), and squares of such
numbers stay far from overflow."""


class ArgValueError(GocError, ValueError):
    """A task-file value does not have the kind its entry needs; the message says which.

    The task file turns it into a :class:`~goc_framework.errors.TaskFileError` naming the
    file and the entry.
    """


def read_name(value: Any, what: str = "name") -> str:
    """A name field (keypoint, node, agent, subtask, ...): a string.

    Args:
        value: The parsed value.
        what: What the name names, for the message (``"keypoint name"``).

    Returns:
        ``value``.

    Raises:
        ArgValueError: ``value`` is not a string (a list, a mapping, a number).
    """
    if not isinstance(value, str):
        raise ArgValueError(f"must be a {what} (a string), got {describe(value)}")
    return value


def read_number(value: Any, positive: bool = False) -> float:
    """A finite number of magnitude at most :data:`MAX_MAGNITUDE`, as a float.

    Args:
        value: The parsed value (an int or a float; a bool is no number).
        positive: Whether it must be ``> 0``.

    Returns:
        ``float(value)``.

    Raises:
        ArgValueError: Not a number, not finite, too large, or not positive when it must be.
    """
    if not isinstance(value, int | float) or isinstance(value, bool):
        raise ArgValueError(f"must be a float, got {describe(value)}")
    x = _as_float(value)
    if not np.isfinite(x) or (positive and x <= 0):
        sign = "positive " if positive else ""
        raise ArgValueError(f"must be a {sign}finite number, got {describe(value)}")
    if abs(x) > MAX_MAGNITUDE:
        raise ArgValueError(
            f"must be a number of magnitude at most {MAX_MAGNITUDE:g} [m or rad], "
            f"got {describe(value)}"
        )
    return x


def _as_float(value: int | float) -> float:
    """``float(value)``; an integer beyond the float range is kept as a large finite float.

    ``float()`` of an integer that large raises ``OverflowError``; whatever it is, it is
    far beyond :data:`MAX_MAGNITUDE`, so its sign times ``sys.float_info.max`` stands for it.
    """
    try:
        return float(value)
    except OverflowError:
        return -sys.float_info.max if value < 0 else sys.float_info.max


def read_vec3(value: Any) -> np.ndarray:
    """``[x, y, z]``: three finite numbers, each of magnitude at most :data:`MAX_MAGNITUDE`.

    Raises:
        ArgValueError: Not a list of three numbers, or one of them not finite or too large.
    """
    if (
        not isinstance(value, Sequence)
        or isinstance(value, str)
        or len(value) != POINT_DIM
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        raise ArgValueError(f"must be a list of 3 numbers [x, y, z], got {describe(value)}")
    vec = np.array([_as_float(v) for v in value], dtype=float)
    if not np.all(np.isfinite(vec)):
        raise ArgValueError(f"must be a list of 3 finite numbers [x, y, z], got {describe(value)}")
    if np.any(np.abs(vec) > MAX_MAGNITUDE):
        raise ArgValueError(
            f"must be a list of 3 numbers of magnitude at most {MAX_MAGNITUDE:g} [m], "
            f"got {describe(value)}"
        )
    return vec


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


@dataclass(frozen=True)
class Arg:
    """One argument of a constraint type's task-file entry (``{type: ..., NAME: value}``).

    Attributes:
        name: The key in the task-file entry.
        kind: How the task file reads the value: ``"keypoint"`` (a keypoint name),
            ``"number"`` (a finite number), ``"positive"`` (a positive finite number),
            ``"vec3"`` (``[x, y, z]``), ``"actor"`` (the name of one of the node's actors,
            read as its index) or ``"actors"`` (a list of two such names).
        doc: What the argument means, with its unit in brackets.
        required: Whether every entry of the type must give it.
        field: The dataclass field of the constraint the value sets; ``""`` means
            :attr:`name`. An absent optional argument leaves the field at its default.
    """

    name: str
    kind: ArgKind
    doc: str
    required: bool = False
    field: str = ""

    @property
    def target(self) -> str:
        """The dataclass field this argument sets."""
        return self.field or self.name

    def read(self, value: Any) -> Any:
        """The value of this argument in a task-file entry, checked by its :attr:`kind`.

        Names (``keypoint``, ``actor``, ``actors``) are checked to be strings and returned
        as given (the task file resolves them); numbers come back as finite floats,
        ``vec3`` as a ``(3,)`` array.

        Raises:
            ArgValueError: The value does not have the kind; the message says what it needs.
            TypeError: :attr:`kind` is unknown (a registration error).
        """
        match self.kind:
            case "keypoint":
                return read_name(value, "keypoint name")
            case "number" | "positive":
                return read_number(value, positive=self.kind == "positive")
            case "vec3":
                return read_vec3(value)
            case "actor":
                return read_name(value, "actor name")
            case "actors":
                if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 2:
                    raise ArgValueError(f"must name exactly two actors, got {describe(value)}")
                return tuple(read_name(v, "actor name") for v in value)
        raise TypeError(f"argument {self.name!r} has an unknown kind {self.kind!r}")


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

    Subclasses set :attr:`operands` and implement :meth:`value` and :meth:`jacobian`. A
    subclass usable in task files also declares its registration (``type_name``,
    ``summary``, ``args``, ``affine`` and, where they hold, ``agent_only`` / ``edge_only``)
    and is decorated with :func:`~goc_framework.model.constraints.registry.register`; the
    task-file schema, the solvers' affine test and the documentation table derive from it.

    Attributes:
        type_name: The ``type:`` of this constraint in task files.
        summary: One line on what the constraint means (the documentation table's cell).
        args: The task-file arguments besides ``type``, in documentation order.
        affine: Whether ``phi`` is affine in ``z`` (constant Jacobian), so a solver may
            evaluate its rows once as ``A w + b``. Read through
            :func:`~goc_framework.model.constraints.registry.is_affine`, which takes it from
            the class itself only: a subclass that changes ``phi`` must restate it.
        agent_only: Whether it reads an acting agent (its configuration or gripper), so it
            may not appear in a task's ``goal``.
        edge_only: Whether it may only appear on edges.
        gripper: Gripper command implied when the node completes: ``"close"``, ``"open"``
            or ``None``.
        operands: The operands, in the order they are stacked into ``z``.
        tol: Tolerance folded into ``phi`` [m or rad].
    """

    type_name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    args: ClassVar[tuple[Arg, ...]] = ()
    affine: ClassVar[bool] = False
    agent_only: ClassVar[bool] = False
    edge_only: ClassVar[bool] = False
    gripper: ClassVar[str | None] = None
    operands: tuple[Operand, ...] = ()
    tol: float = 0.0

    @classmethod
    def check_entry(cls, values: Mapping[str, Any], n_actors: int) -> str | None:
        """A rule across a task-file entry's arguments that the entry breaks, if any.

        Args:
            values: The entry's given arguments by name, already read by their kind
                (numbers as ``float``, actor names as indices).
            n_actors: Number of actors of the node or edge the entry is on.

        Returns:
            ``None`` when the entry is valid, else the error message.
        """
        return None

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

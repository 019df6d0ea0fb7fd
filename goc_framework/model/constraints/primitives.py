"""The primitive constraint library of task files.

Notation: ``q = (x, y, z, theta)`` an acting agent's configuration, ``q_p = q[:3]`` its
gripper position [m], ``theta = q[3]`` its tilt [rad]; ``p_k`` keypoint ``k`` [m]. Every
constraint is ``phi(z) <= 0`` (see :mod:`goc_framework.model.constraints.base`). Box-shaped
equalities ``|d| <= tol`` are written as the ``2 * 3`` linear rows ``(d - tol, -d - tol)``.

Each class carries its task-file registration (``type_name``, ``summary``, ``args``,
``affine``, ...; see :mod:`goc_framework.model.constraints.registry`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from goc_framework.model.constraints.base import (
    POINT_DIM,
    Arg,
    Constraint,
    Operand,
    actor,
    keypoint,
    param,
)
from goc_framework.model.constraints.registry import CONSTRAINT_TYPES, register

_EYE3 = np.eye(POINT_DIM)

_ACTOR = Arg(
    "actor",
    "actor",
    "which of the node's actors it binds (needed at nodes with several; default the first)",
    field="actor_index",
)


def _keypoint_arg(doc: str, name: str = "keypoint") -> Arg:
    """A required keypoint-name argument (``keypoint`` sets the field ``keypoint_name``)."""
    field_name = "keypoint_name" if name == "keypoint" else ""
    return Arg(name, "keypoint", doc, required=True, field=field_name)


def _tol_arg(doc: str) -> Arg:
    """The optional positive ``tol`` argument."""
    return Arg("tol", "positive", doc)


def _bounds_problem(values: Mapping[str, Any]) -> str | None:
    """What is wrong with an entry's ``min`` / ``max`` pair (at least one, ``min <= max``)."""
    lo, hi = values.get("min"), values.get("max")
    if lo is None and hi is None:
        return "needs `min`, `max` or both"
    if lo is not None and hi is not None and lo > hi:
        return f"min {lo} > max {hi}"
    return None


def _bound_signs(lower: float | None, upper: float | None) -> list[tuple[float, float]]:
    """``(sign, bound)`` per given bound: ``(-1, lower)`` then ``(1, upper)``."""
    rows = []
    if lower is not None:
        rows.append((-1.0, float(lower)))
    if upper is not None:
        rows.append((1.0, float(upper)))
    return rows


def _box_rows(d: np.ndarray, tol: float) -> np.ndarray:
    """``(d - tol, -d - tol)``: ``<= 0`` iff ``|d_i| <= tol`` for every component."""
    return np.concatenate([d - tol, -d - tol])


def _box_jacobian(dd_dz: np.ndarray) -> np.ndarray:
    """Jacobian of :func:`_box_rows` given ``d d / d z`` of shape ``(3, n)``."""
    return np.vstack([dd_dz, -dd_dz])


def _norm_and_unit(e: np.ndarray) -> tuple[float, np.ndarray]:
    """``(|e|, e / |e|)`` with the unit vector set to zero at ``e = 0``."""
    n = float(np.linalg.norm(e))
    return n, (e / n if n > 1e-12 else np.zeros_like(e))


@register
@dataclass(repr=False)
class Grasp(Constraint):
    """The acting gripper at the keypoint (plus ``offset``); the gripper closes.

    ``d = q_p - p_k - offset``, ``phi = (d - tol, -d - tol)``.
    """

    type_name: ClassVar[str] = "grasp"
    summary: ClassVar[str] = "the acting gripper at the keypoint (+offset); the gripper closes"
    args: ClassVar[tuple[Arg, ...]] = (
        _keypoint_arg("the keypoint the gripper takes"),
        _tol_arg("per-axis tolerance of the gripper position [m]"),
        Arg("offset", "vec3", "gripper position relative to the keypoint [m]"),
        _ACTOR,
    )
    affine: ClassVar[bool] = True
    agent_only: ClassVar[bool] = True
    gripper: ClassVar[str | None] = "close"
    keypoint_name: str
    tol: float = 0.01
    offset: np.ndarray = field(default_factory=lambda: np.zeros(POINT_DIM))
    actor_index: int = 0

    def __post_init__(self) -> None:
        self.offset = np.asarray(self.offset, dtype=float).reshape(POINT_DIM)
        self.operands = (actor(self.actor_index), keypoint(self.keypoint_name))

    def value(self, z: np.ndarray) -> np.ndarray:
        q, p = self.split(z)
        return _box_rows(q[:3] - p - self.offset, self.tol)

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        dd = np.zeros((POINT_DIM, self.size))
        dd[:, 0:3] = _EYE3
        dd[:, 4:7] = -_EYE3
        return _box_jacobian(dd)


@register
@dataclass(repr=False)
class Release(Constraint):
    """The gripper opens; no geometric rows (``phi`` is empty, so nothing to linearise)."""

    type_name: ClassVar[str] = "release"
    summary: ClassVar[str] = "the gripper opens"
    args: ClassVar[tuple[Arg, ...]] = (_keypoint_arg("the keypoint the gripper lets go of"), _ACTOR)
    affine: ClassVar[bool] = False
    agent_only: ClassVar[bool] = True
    gripper: ClassVar[str | None] = "open"
    keypoint_name: str
    actor_index: int = 0

    def __post_init__(self) -> None:
        self.operands = ()

    def value(self, z: np.ndarray) -> np.ndarray:
        return np.zeros(0)

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        return np.zeros((0, 0))

    def keypoints(self) -> tuple[str, ...]:
        return (self.keypoint_name,)


@register
@dataclass(repr=False)
class Hold(Constraint):
    """Edge constraint: the keypoint moves rigidly with the acting gripper.

    ``e = p_k - q_p - r`` with ``r`` the grasp offset recorded when the grasp completed
    (parameter ``offset:<keypoint>``); ``phi = |e| - tol``. Its violation triggers
    backtracking.
    """

    type_name: ClassVar[str] = "hold"
    summary: ClassVar[str] = (
        "the keypoint moves rigidly with the gripper that grasped it; its violation backtracks"
    )
    args: ClassVar[tuple[Arg, ...]] = (
        _keypoint_arg("the grasped keypoint"),
        _tol_arg("distance tolerance from its rigid position ``|e|`` [m]"),
    )
    affine: ClassVar[bool] = False
    agent_only: ClassVar[bool] = True
    edge_only: ClassVar[bool] = True
    keypoint_name: str
    tol: float = 0.02
    actor_index: int = 0

    def __post_init__(self) -> None:
        self.operands = (
            actor(self.actor_index),
            keypoint(self.keypoint_name),
            param(f"offset:{self.keypoint_name}"),
        )

    def value(self, z: np.ndarray) -> np.ndarray:
        q, p, r = self.split(z)
        return np.array([np.linalg.norm(p - q[:3] - r) - self.tol])

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        q, p, r = self.split(z)
        _, u = _norm_and_unit(p - q[:3] - r)
        jac = np.zeros((1, self.size))
        jac[0, 0:3] = -u
        jac[0, 4:7] = u
        jac[0, 7:10] = -u
        return jac


@register
@dataclass(repr=False)
class At(Constraint):
    """Keypoint at a target keypoint plus an offset.

    ``d = p_k - p_t - offset``, ``phi = (d - tol, -d - tol)``.
    """

    type_name: ClassVar[str] = "at"
    summary: ClassVar[str] = "keypoint = target + offset (per axis within tol)"
    args: ClassVar[tuple[Arg, ...]] = (
        _keypoint_arg("the keypoint placed"),
        _keypoint_arg("the keypoint it is placed at", name="target"),
        Arg("offset", "vec3", "keypoint position relative to the target [m]"),
        _tol_arg("per-axis tolerance [m]"),
    )
    affine: ClassVar[bool] = True
    keypoint_name: str
    target: str
    offset: np.ndarray = field(default_factory=lambda: np.zeros(POINT_DIM))
    tol: float = 0.01

    def __post_init__(self) -> None:
        self.offset = np.asarray(self.offset, dtype=float).reshape(POINT_DIM)
        self.operands = (keypoint(self.keypoint_name), keypoint(self.target))

    def value(self, z: np.ndarray) -> np.ndarray:
        p, t = self.split(z)
        return _box_rows(p - t - self.offset, self.tol)

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        return _box_jacobian(np.hstack([_EYE3, -_EYE3]))


@register
@dataclass(repr=False)
class Above(At):
    """Keypoint directly above a target at ``height`` [m].

    :class:`At` with offset ``(0, 0, height)``.
    """

    type_name: ClassVar[str] = "above"
    summary: ClassVar[str] = "keypoint directly above target at `height`"
    args: ClassVar[tuple[Arg, ...]] = (
        _keypoint_arg("the keypoint placed"),
        _keypoint_arg("the keypoint it is placed above", name="target"),
        Arg("height", "number", "height of the keypoint above the target [m]", required=True),
        _tol_arg("per-axis tolerance [m]"),
    )
    affine: ClassVar[bool] = True
    height: float = 0.0

    def __post_init__(self) -> None:
        self.offset = np.array([0.0, 0.0, float(self.height)])
        super().__post_init__()


@register
@dataclass(repr=False)
class Distance(Constraint):
    """Distance between two keypoints within ``[min, max]`` [m].

    ``n = |p_a - p_b|``, rows ``min - n`` and/or ``n - max``.
    """

    type_name: ClassVar[str] = "distance"
    summary: ClassVar[str] = "distance between two keypoints"
    args: ClassVar[tuple[Arg, ...]] = (
        _keypoint_arg("one keypoint"),
        _keypoint_arg("the other keypoint", name="other"),
        Arg("min", "number", "least distance [m] (give `min`, `max` or both)"),
        Arg("max", "number", "greatest distance [m]"),
    )
    affine: ClassVar[bool] = False
    keypoint_name: str
    other: str
    min: float | None = None
    max: float | None = None

    def __post_init__(self) -> None:
        self.operands = (keypoint(self.keypoint_name), keypoint(self.other))

    @classmethod
    def check_entry(cls, values: Mapping[str, Any], n_actors: int) -> str | None:
        return _bounds_problem(values)

    def _signs(self) -> list[tuple[float, float]]:
        """Rows as ``(sign, bound)`` with ``phi = sign * (n - bound)``."""
        return _bound_signs(self.min, self.max)

    def value(self, z: np.ndarray) -> np.ndarray:
        a, b = self.split(z)
        n = float(np.linalg.norm(a - b))
        return np.array([s * (n - bound) for s, bound in self._signs()])

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        a, b = self.split(z)
        _, u = _norm_and_unit(a - b)
        return np.array([s * np.concatenate([u, -u]) for s, _ in self._signs()]).reshape(-1, 6)


@register
@dataclass(repr=False)
class Height(Constraint):
    """Keypoint height at least ``min`` less ``tol`` [m]: ``phi = min - p_z - tol``.

    ``tol`` (default 0) is the slack a world's tracking may use; planning scales it (see
    :func:`~goc_framework.planning.problems.waypoint.tightened`), so a plan keeps a margin.
    """

    type_name: ClassVar[str] = "height"
    summary: ClassVar[str] = "keypoint z >= min - tol"
    args: ClassVar[tuple[Arg, ...]] = (
        _keypoint_arg("the keypoint"),
        Arg("min", "number", "least height of the keypoint [m]", required=True),
        _tol_arg("slack below `min` a world's tracking may use [m]"),
    )
    affine: ClassVar[bool] = True
    keypoint_name: str
    min: float = 0.0
    tol: float = 0.0

    def __post_init__(self) -> None:
        self.operands = (keypoint(self.keypoint_name),)

    def value(self, z: np.ndarray) -> np.ndarray:
        return np.array([self.min - z[2] - self.tol])

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        return np.array([[0.0, 0.0, -1.0]])


@register
@dataclass(repr=False)
class Tilt(Constraint):
    """Tilt of the held object (= the acting gripper's ``theta``) within ``[min, max]`` [rad].

    Rows ``min - theta - tol`` and/or ``theta - max - tol``; ``tol`` [rad] (default 0) is
    the slack a world's tracking may use, scaled down for planning like every ``tol``.
    """

    type_name: ClassVar[str] = "tilt"
    summary: ClassVar[str] = (
        "tilt of the held object (the gripper's theta) within [min - tol, max + tol]"
    )
    args: ClassVar[tuple[Arg, ...]] = (
        _keypoint_arg("the held keypoint, whose object tilts with the gripper"),
        Arg("min", "number", "least tilt [rad] (give `min`, `max` or both)"),
        Arg("max", "number", "greatest tilt [rad]"),
        _ACTOR,
        _tol_arg("slack outside [min, max] a world's tracking may use [rad]"),
    )
    affine: ClassVar[bool] = True
    agent_only: ClassVar[bool] = True
    keypoint_name: str
    min: float | None = None
    max: float | None = None
    actor_index: int = 0
    tol: float = 0.0

    def __post_init__(self) -> None:
        self.operands = (actor(self.actor_index),)

    @classmethod
    def check_entry(cls, values: Mapping[str, Any], n_actors: int) -> str | None:
        return _bounds_problem(values)

    def _signs(self) -> list[tuple[float, float]]:
        return _bound_signs(self.min, self.max)

    def value(self, z: np.ndarray) -> np.ndarray:
        return np.array([s * (z[3] - bound) - self.tol for s, bound in self._signs()])

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        return np.array([[0.0, 0.0, 0.0, s] for s, _ in self._signs()]).reshape(-1, 4)

    def keypoints(self) -> tuple[str, ...]:
        return (self.keypoint_name,)


@register
@dataclass(repr=False)
class Apart(Constraint):
    """Two acting agents' grippers at least ``min`` apart [m]: ``phi = min - |q_a,p - q_b,p|``."""

    type_name: ClassVar[str] = "apart"
    summary: ClassVar[str] = "two acting agents' grippers at least `min` apart"
    args: ClassVar[tuple[Arg, ...]] = (
        Arg("min", "positive", "least distance between the two grippers [m]", required=True),
        Arg("actors", "actors", "the two actors (default: the node's first two)"),
    )
    affine: ClassVar[bool] = False
    agent_only: ClassVar[bool] = True
    min: float = 0.1
    actors: tuple[int, int] = (0, 1)

    def __post_init__(self) -> None:
        self.operands = (actor(self.actors[0]), actor(self.actors[1]))

    @classmethod
    def check_entry(cls, values: Mapping[str, Any], n_actors: int) -> str | None:
        if "actors" not in values and n_actors < 2:
            return f"`{cls.type_name}` needs a node with at least two actors"
        return None

    def value(self, z: np.ndarray) -> np.ndarray:
        a, b = self.split(z)
        return np.array([self.min - np.linalg.norm(a[:3] - b[:3])])

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        a, b = self.split(z)
        _, u = _norm_and_unit(a[:3] - b[:3])
        return np.concatenate([-u, [0.0], u, [0.0]]).reshape(1, 8)


@dataclass(repr=False)
class Reach(Constraint):
    """Implicit: an agent's gripper inside its reach sphere, ``phi = |q_p - base| - reach``."""

    type_name: ClassVar[str] = "reach"
    affine: ClassVar[bool] = False
    base: np.ndarray = field(default_factory=lambda: np.zeros(POINT_DIM))
    reach: float = 1.0
    actor_index: int = 0

    def __post_init__(self) -> None:
        self.base = np.asarray(self.base, dtype=float).reshape(POINT_DIM)
        self.operands = (actor(self.actor_index),)

    def value(self, z: np.ndarray) -> np.ndarray:
        return np.array([np.linalg.norm(z[:3] - self.base) - self.reach])

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        _, u = _norm_and_unit(z[:3] - self.base)
        return np.concatenate([u, [0.0]]).reshape(1, 4)


@dataclass(repr=False)
class ReachHole(Constraint):
    """Implicit: an agent's gripper outside the hole of its workspace's shell.

    ``phi = r_min - |q_p - centre|`` [m] (the inner row of a
    :class:`~goc_framework.model.workspace.Workspace`; :class:`Reach` is its outer row).
    """

    type_name: ClassVar[str] = "reach_hole"
    affine: ClassVar[bool] = False
    centre: np.ndarray = field(default_factory=lambda: np.zeros(POINT_DIM))
    r_min: float = 0.0
    actor_index: int = 0

    def __post_init__(self) -> None:
        self.centre = np.asarray(self.centre, dtype=float).reshape(POINT_DIM)
        self.operands = (actor(self.actor_index),)

    def value(self, z: np.ndarray) -> np.ndarray:
        return np.array([self.r_min - np.linalg.norm(z[:3] - self.centre)])

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        _, u = _norm_and_unit(z[:3] - self.centre)
        return np.concatenate([-u, [0.0]]).reshape(1, 4)


__all__ = [
    "CONSTRAINT_TYPES",
    "Above",
    "Apart",
    "At",
    "Distance",
    "Grasp",
    "Height",
    "Hold",
    "Operand",
    "Reach",
    "ReachHole",
    "Release",
    "Tilt",
]

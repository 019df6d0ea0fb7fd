"""Which way each gripper points: the world's grasp-orientation policy.

The planner plans the TCP position and a tilt ``theta`` [rad]; the orientation around them is
the world's. Two grasps:

- ``down`` (every body by default): the TCP ``z`` axis points down, rotated about the vertical by a
  yaw aligned to the body (``body_yaw + k pi/2`` nearest the arm's home yaw, or a quarter turn
  from it for the :data:`TURNED_KINDS`, which are tilted to pour); ``theta`` turns
  the gripper about its own ``y`` axis (the line through the fingers):
  ``R = R_z(yaw) D R_y(theta)`` with ``D = diag(1, -1, -1)``.
- a handle (a grasp point off a body's centre, see :mod:`goc_maniskill.binding`) is taken
  ``down`` with the fingers closing across it: the line through the fingers perpendicular
  to the direction from the body's centre to the handle.
- ``side`` (the kinds in ``side_kinds``, e.g. cups): the TCP ``z`` axis points horizontally
  across the line from the arm's base to the cup, the fingers close horizontally on its
  walls, the hand stays clear of the opening, and ``theta`` rolls the wrist about the
  approach axis (pouring sideways):
  ``R = S(phi) R_z(theta)`` with ``S(phi)`` the side grasp at heading ``phi``.

An open gripper whose target lies within ``radius`` of a free body takes that body's grasp;
a closed gripper keeps the grasp it closed with; an open gripper far from every body keeps
its last grasp, and so does one whose TCP is still within :data:`RELEASE_KEEP` of where it
last opened (a wrist turning with the fingers around what it just released drags it along).
The observed ``theta`` is the rotation about the grasp's tilt axis that best matches the
TCP's orientation (well defined while the wrist turns between grasps).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from goc_maniskill.binding import HANDLE

DOWN = np.diag([1.0, -1.0, -1.0])
"""TCP orientation of a top-down grasp at yaw 0."""
QUARTER = np.pi / 2
MODES = ("down", "side")
SIDE_KINDS: tuple[str, ...] = ()
"""Body kinds grasped from the side by default: none (a Panda's side grasp of a cup near its
base runs its hand into the table clearance; top-down grasps lift cups well)."""
SIDE_TURN = -np.pi / 2
"""Side grasps approach across the base -> body line: heading = bearing + this [rad].

A Panda reaches a cup near its base from this side at every tilt in ``[-2, 2]`` rad; straight
from the base the wrist runs into its limits when tilted."""


TURNED_KINDS: tuple[str, ...] = ("cup",)
"""Body kinds gripped with the line through the fingers a quarter turn from the arm's neutral
yaw: a Panda tilts a top-gripped cup about that line by +-2.4 rad without moving the TCP,
against about 0.8 rad one way at the neutral yaw (measured by IK at the pouring spot)."""


RELEASE_KEEP = 0.05
"""An open gripper keeps its grasp until its TCP is this far from where it opened [m]."""


def rot_z(a: float) -> np.ndarray:
    """Rotation by ``a`` [rad] about ``z``."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(a: float) -> np.ndarray:
    """Rotation by ``a`` [rad] about ``y``."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def side(phi: float) -> np.ndarray:
    """The side grasp at heading ``phi`` [rad]: TCP ``z = (cos phi, sin phi, 0)``, ``x`` down."""
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[0.0, -s, c], [0.0, c, s], [-1.0, 0.0, 0.0]])


def nominal(mode: str, angle: float) -> np.ndarray:
    """The untilted TCP orientation of a grasp (``angle``: yaw or heading [rad])."""
    return rot_z(angle) @ DOWN if mode == "down" else side(angle)


def tilted(mode: str, angle: float, theta: float) -> np.ndarray:
    """The TCP orientation of a grasp tilted by ``theta`` [rad] (see the module docstring)."""
    tilt = rot_y(theta) if mode == "down" else rot_z(theta)
    return nominal(mode, angle) @ tilt


def tilt_of(mode: str, angle: float, rot: np.ndarray) -> float:
    """The tilt [rad] about the grasp's tilt axis closest to ``rot`` (least squares)."""
    m = nominal(mode, angle).T @ rot
    if mode == "down":
        return float(np.arctan2(m[0, 2] - m[2, 0], m[0, 0] + m[2, 2]))
    return float(np.arctan2(m[1, 0] - m[0, 1], m[0, 0] + m[1, 1]))


def down_yaw(rot: np.ndarray) -> float:
    """Yaw [rad] of a top-down TCP orientation (from its ``y`` axis)."""
    return float(np.arctan2(rot[0, 1], -rot[1, 1]))


def wrap(a: float) -> float:
    """``a`` [rad] wrapped into ``(-pi, pi]``."""
    return float(np.pi - (np.pi - a) % (2 * np.pi))


def nearest_yaw(body_yaw: float, neutral: float, period: float = QUARTER) -> float:
    """The yaw ``body_yaw + k period`` closest to ``neutral`` [rad] (within ``period / 2``)."""
    k = np.round(wrap(neutral - body_yaw) / period)
    return neutral + wrap(body_yaw + k * period - neutral)


class GraspOrientation:
    """Per-agent grasp mode and angle (see the module docstring).

    Args:
        home_rots: ``(M, 3, 3)`` TCP orientations at home (top-down).
        bases: ``(M, 2)`` arm base positions ``x, y`` [m].
        radius: Horizontal distance at which an open gripper takes a body's grasp [m].
        side_kinds: Body kinds grasped from the side.
        turned_kinds: Body kinds gripped a quarter turn from the neutral yaw
            (:data:`TURNED_KINDS`).
    """

    def __init__(
        self,
        home_rots: np.ndarray,
        bases: np.ndarray,
        radius: float,
        side_kinds: tuple[str, ...] = SIDE_KINDS,
        turned_kinds: tuple[str, ...] = TURNED_KINDS,
    ) -> None:
        m = len(home_rots)
        self.neutral = np.array([down_yaw(r) for r in home_rots])
        self.mode = ["down"] * m
        self.angle = self.neutral.copy()
        self.bases = np.asarray(bases, float).reshape(m, 2)
        self.radius = float(radius)
        self.side_kinds = tuple(side_kinds)
        self.turned_kinds = tuple(turned_kinds)
        self.opened_at: list[np.ndarray | None] = [None] * m

    def opened(self, j: int, tcp: np.ndarray) -> None:
        """Gripper ``j`` opened with its TCP at ``tcp`` [m]."""
        self.opened_at[j] = np.asarray(tcp, float)[:3].copy()

    def _releasing(self, j: int, tcp: np.ndarray | None) -> bool:
        """Whether gripper ``j`` is still within :data:`RELEASE_KEEP` of where it opened."""
        at = self.opened_at[j]
        if tcp is None or at is None:
            return False
        return float(np.linalg.norm(np.asarray(tcp, float)[:3] - at)) < RELEASE_KEEP

    def update(
        self,
        targets: np.ndarray,
        closed: np.ndarray,
        bodies: Mapping[str, tuple[np.ndarray, float, str]],
        tcps: np.ndarray | None = None,
    ) -> None:
        """Choose each open gripper's grasp from the free body nearest its target.

        Args:
            targets: ``(M, >=2)`` target TCP positions [m].
            closed: ``(M,)`` gripper states.
            bodies: Free body name -> (``x, y`` [m], yaw [rad], kind).
            tcps: ``(M, 3)`` current TCP positions [m] (``None``: no release keeping).
        """
        for j in range(len(self.mode)):
            if closed[j] or not bodies:
                continue
            if self._releasing(j, None if tcps is None else tcps[j]):
                continue
            xy, yaw, kind = min(
                bodies.values(), key=lambda b: float(np.linalg.norm(b[0] - targets[j, :2]))
            )
            if np.linalg.norm(xy - targets[j, :2]) > self.radius:
                continue
            if kind == HANDLE:
                # the finger line (TCP y) across the handle: yaw = direction + k pi
                self.mode[j], self.angle[j] = "down", nearest_yaw(yaw, self.neutral[j], np.pi)
            elif kind in self.side_kinds:
                rel = xy - self.bases[j]
                heading = float(np.arctan2(rel[1], rel[0])) + SIDE_TURN
                self.mode[j], self.angle[j] = "side", heading
            else:
                turn = QUARTER if kind in self.turned_kinds else 0.0
                self.mode[j], self.angle[j] = "down", nearest_yaw(yaw, self.neutral[j] + turn)

    def rotation(self, j: int, theta: float) -> np.ndarray:
        """Target TCP orientation of agent ``j`` at tilt ``theta`` [rad]."""
        return tilted(self.mode[j], self.angle[j], theta)

    def theta(self, j: int, rot: np.ndarray) -> float:
        """Observed tilt [rad] of agent ``j`` whose TCP orientation is ``rot``."""
        return tilt_of(self.mode[j], self.angle[j], rot)

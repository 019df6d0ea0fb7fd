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
once it has one, a different body must be nearer by :data:`SWITCH_MARGIN` to take over (a
target passing between two cubes a few centimetres apart would otherwise swing the wrist
back and forth between their yaws). A box (a body that is neither a handle nor a cup) is
gripped across whichever pair of faces keeps the open fingers clear of its neighbours, and a
held box is turned a quarter turn when its closed fingers would hit a neighbour where it is
placed (decided above that place, once the gripper no longer moves sideways). Otherwise a
closed gripper keeps the grasp it closed with; an open gripper far from every body keeps its
last grasp, and so does one whose TCP is still within :data:`RELEASE_KEEP` of where it last
opened (a wrist turning with the fingers around what it just released drags it along).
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


FINGER_SPAN = 0.045
"""Distance from the TCP to an open finger's outer face along the finger line [m]."""
FINGER_CLEARANCE = 0.045
"""Open fingers this close to a neighbour's centre would land on it [m] (a 4 cm cube's
corner lies 2.8 cm from its centre)."""
CLEARANCE_GAIN = 0.01
"""A box is gripped across its other pair of faces only when that gives this much more room
[m] (see :meth:`GraspOrientation._clear_yaw`)."""
HELD_SPAN = 0.03
"""Distance from the TCP to a finger's outer face closed on a 4 cm box [m]."""
HELD_STILL = 0.005
"""A held box is turned only while its gripper's target is this close to the TCP
horizontally [m]: above where it is put down, not on its way there (a tower passed on the
way is not a neighbour, and a wrist turning beside it would knock it)."""
HELD_REACH = 0.1
"""A held box is turned only for bodies this close to its target [m]."""
UNDER = 0.02
"""Bodies this close to a held box's target are what it is placed on [m]."""
SWITCH_MARGIN = 0.015
"""An open gripper aligned to one body turns to another only when that one is nearer to its
target by this much [m]."""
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


def _finger_room(
    xy: np.ndarray, yaw: float, others: list[np.ndarray], span: float = FINGER_SPAN
) -> float:
    """Least distance [m] from the fingers of a grasp at ``xy``, ``yaw`` to ``others``.

    The fingers lie ``span`` [m] either side of ``xy`` on the finger line, the TCP ``y``
    axis ``R_z(yaw) D e_y = (sin yaw, -cos yaw)``.
    """
    line = np.array([np.sin(yaw), -np.cos(yaw)])
    tips = (xy + span * line, xy - span * line)
    return min(float(np.linalg.norm(t - o)) for t in tips for o in others)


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
        self.aligned: list[str | None] = [None] * m
        self.box = [False] * m
        """Whether each gripper's grasp is of a box (either pair of faces; see _clear_yaw)."""
        """The body (grasp candidate name) each gripper's grasp was last taken from."""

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
            if closed[j] and self.box[j] and bodies:
                still = tcps is None or np.linalg.norm(targets[j, :2] - tcps[j, :2]) < HELD_STILL
                if still:  # above where it goes, not passing by
                    self._turn_held(j, targets[j, :2], bodies)
            if closed[j] or not bodies:
                continue
            if self._releasing(j, None if tcps is None else tcps[j]):
                continue
            name = self._nearest(j, targets[j, :2], bodies)
            if name is None:
                continue
            self.aligned[j] = name
            xy, yaw, kind = bodies[name]
            self.box[j] = False
            if kind == HANDLE:
                # the finger line (TCP y) across the handle: yaw = direction + k pi
                self.mode[j], self.angle[j] = "down", nearest_yaw(yaw, self.neutral[j], np.pi)
            elif kind in self.side_kinds:
                rel = xy - self.bases[j]
                heading = float(np.arctan2(rel[1], rel[0])) + SIDE_TURN
                self.mode[j], self.angle[j] = "side", heading
            elif kind in self.turned_kinds:
                self.mode[j], self.angle[j] = "down", nearest_yaw(yaw, self.neutral[j] + QUARTER)
            else:
                others = [b[0] for n, b in bodies.items() if n.split("@")[0] != name]
                self.mode[j], self.angle[j] = "down", self._clear_yaw(j, xy, yaw, others)
                self.box[j] = True

    def _turn_held(
        self, j: int, target: np.ndarray, bodies: Mapping[str, tuple[np.ndarray, float, str]]
    ) -> None:
        """Turn a held box a quarter turn when its fingers would hit a neighbour at ``target``.

        A box turned by a quarter turn about the vertical fills the same place, so a gripper
        carrying one may grip it the other way round: it does when the closed fingers
        (:data:`HELD_SPAN` from the centre) would come within :data:`FINGER_CLEARANCE` of a
        body within :data:`HELD_REACH` of ``target`` (``x, y`` [m]; bodies nearer than
        :data:`UNDER` are the stack it is placed on) and the turn gives
        :data:`CLEARANCE_GAIN` more room.
        """
        others = [
            b[0]
            for b in bodies.values()
            if UNDER < float(np.linalg.norm(b[0] - target)) < HELD_REACH
        ]
        if not others:
            return
        now = float(self.angle[j])
        turned = now + (QUARTER if wrap(self.neutral[j] - now) > 0 else -QUARTER)
        room_now = _finger_room(target, now, others, HELD_SPAN)
        room_turned = _finger_room(target, turned, others, HELD_SPAN)
        if room_now < FINGER_CLEARANCE and room_turned > room_now + CLEARANCE_GAIN:
            self.angle[j] = turned

    def _clear_yaw(self, j: int, xy: np.ndarray, yaw: float, others: list[np.ndarray]) -> float:
        """The grasp yaw of a box at ``xy`` whose fingers keep clear of its neighbours [rad].

        A box may be gripped across either pair of faces: ``body_yaw + k pi/2`` nearest the
        neutral yaw, or the next quarter turn towards it. The other is taken when the open
        fingers (:data:`FINGER_SPAN` either side of the centre along the finger line) of
        the first come within :data:`FINGER_CLEARANCE` of a neighbour's centre (``others``,
        ``x, y`` [m]) and the other has :data:`CLEARANCE_GAIN` more room. "The first" is the
        yaw the gripper already has when it is one of the two (so the choice does not flip
        back and forth as the target moves), else the one nearest the neutral yaw.
        """
        first = nearest_yaw(yaw, self.neutral[j])
        second = first + (QUARTER if wrap(self.neutral[j] - first) > 0 else -QUARTER)
        if not others:
            return first
        room = {a: _finger_room(xy, a, others) for a in (first, second)}
        kept = min(room, key=lambda a: abs(wrap(a - self.angle[j])))
        base = kept if abs(wrap(kept - self.angle[j])) < QUARTER / 2 else first
        other = second if base == first else first
        if room[base] < FINGER_CLEARANCE and room[other] > room[base] + CLEARANCE_GAIN:
            return other
        return base

    def _nearest(
        self, j: int, target: np.ndarray, bodies: Mapping[str, tuple[np.ndarray, float, str]]
    ) -> str | None:
        """The body whose grasp gripper ``j`` takes (``None``: none within :attr:`radius`).

        The nearest body to ``target`` (``x, y`` [m]), unless the body it is aligned to is
        also within the radius and no more than :data:`SWITCH_MARGIN` farther.
        """
        dist = {n: float(np.linalg.norm(b[0] - target)) for n, b in bodies.items()}
        best = min(dist, key=lambda n: dist[n])
        if dist[best] > self.radius:
            return None
        kept = self.aligned[j]
        if kept in dist and dist[kept] <= min(self.radius, dist[best] + SWITCH_MARGIN):
            return kept
        return best

    def rotation(self, j: int, theta: float) -> np.ndarray:
        """Target TCP orientation of agent ``j`` at tilt ``theta`` [rad]."""
        return tilted(self.mode[j], self.angle[j], theta)

    def theta(self, j: int, rot: np.ndarray) -> float:
        """Observed tilt [rad] of agent ``j`` whose TCP orientation is ``rot``."""
        return tilt_of(self.mode[j], self.angle[j], rot)

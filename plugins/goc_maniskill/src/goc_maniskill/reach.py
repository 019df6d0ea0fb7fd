"""Where a Panda reaches with its grasp orientation: a conservative workspace from its kinematics.

Frames: ``B`` an arm's base (``z`` up along joint 1, ``x`` ahead), ``W`` the world. Joint 1
turns the whole arm about ``B``'s ``z`` axis, so a grasp pose at azimuth ``phi`` is reached
with the joints of the same pose at azimuth 0, joint 1 turned by ``phi``. The region is
therefore sampled once, in the arm's vertical plane ahead of the base:

- heights ``z`` [m] of the table-top band :data:`Z_BAND` above the base;
- horizontal distances ``rho`` [m] ahead of joint 1's axis;
- grasp yaws relative to the radial direction (:data:`YAWS` over half a turn: the gripper
  is symmetric under a half turn), each with the TCP pointing straight down or leaning out
  or in by one of :data:`TILTS` (the world tracks the orientation softly, so an arm near
  the edge of its reach leans its hand out, and near its base in; :func:`grasp_rotation`).

Each pose is solved by SAPIEN's pinocchio IK (sweeping ``rho`` out and in from
:data:`RHO_START`, each solve from its neighbour's solution) and counts when it converges
within the joint limits, with joint 1 within :data:`JOINT1_SPAN` of zero and the TCP within
:data:`POSITION_TOL` of the point. A sample is feasible when every yaw reaches it with
some tilt. The shell is the longest run, in distance ``r`` from its centre, of feasible
samples, shrunk by half a sample step at each end; the centre is on joint 1's axis, at the
shoulder (joint 2's axis) or below it (:data:`CENTRE_DROPS`: a downward TCP hangs about
0.21 m below the wrist), wherever the shell covers the most samples. Joint 1 turns
``+-2.90`` rad, so every azimuth within ``+-(2.90 - JOINT1_SPAN)`` of ahead is covered; the
region keeps the half space ahead of the base along the world axis closest to the base's
``x`` axis (at most 45 degrees off, so every point of it is within 135 degrees of ahead),
written as one bound of the workspace box, with the height band as its ``z`` bounds.

The sampled plane depends only on the robot model (its links and joint limits), so it is
computed once per model (about three thousand IK solves, about 0.3 s) and placed at each
robot's base pose whenever the world is asked.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from goc_framework.errors import GocError
from goc_framework.model.workspace import Workspace
from goc_maniskill.kinematics import ARM_DOF, TCP_LINK

SHOULDER_LINK = "panda_link2"
"""The link whose origin (on joint 2's axis) is the shell's centre, lowered by one of
:data:`CENTRE_DROPS`."""
CENTRE_DROPS: tuple[float, ...] = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25)
"""How far below the shoulder the shell's centre may sit [m]: a top-down TCP hangs about
0.21 m below the wrist, so the TCP's reach is a shell about a point below the shoulder; the
drop whose shell covers the most samples wins."""
Z_BAND: tuple[float, float] = (0.0, 0.4)
"""Heights of the TCP above the base the region covers [m]: the table top and what is
carried or held above it (ManiSkill's ``PickCube-v1`` goals reach 0.32 m); up to 0.4 m the
shell is as wide as for the table top alone."""
RHO_STEP = 0.02
"""Spacing of the sampled horizontal distances [m]."""
RHO_MAX = 1.0
"""Farthest sampled horizontal distance [m] (a Panda reaches about 0.85 m)."""
RHO_START = 0.45
"""Horizontal distance [m] the sweeps start from (well inside the reach), going out and in,
each solve starting from its neighbour's solution."""
Z_STEP = 0.05
"""Spacing of the sampled heights [m]."""
YAWS = 2
"""Grasp yaws sampled over half a turn (joint 7 turns the hand: the reach hardly depends on
the yaw)."""
TILTS: tuple[float, ...] = (0.0, 0.15, 0.3, -0.15, -0.3)
"""Tilts of the TCP's approach axis from straight down [rad] a sample may use, positive
away from the base: the world tracks the TCP's orientation softly
(``JointStepOptions.w_rot``), so an arm at the edge of its reach leans its hand out by some
tenths of a radian (the ManiSkill ``TwoRobotStackCube`` goal lies 0.85 m from the right
arm's base, about 5 cm beyond its strictly top-down reach), and one reaching close to its
base leans it in (straight down, the TCP reaches the table top from 0.24 m out, leaning in
from 0.20 m; a cube of the 8x3 stacking scene lies 0.24 m from an arm's base)."""
TILT_MAX = max(abs(t) for t in TILTS)
"""Largest tilt [rad] a point of the region may need."""
JOINT1_SPAN = 0.5
"""Largest ``|q_1|`` [rad] of a sample's IK solution: with it, turning joint 1 by up to
135 degrees stays within its limits (``2.90 - 0.5 > 3 pi / 4``)."""
MISSES = 3
"""Failed samples in a row after which a sweep stops (the rest count as failed)."""
IK_ITERATIONS = 200
"""Iterations of each IK solve."""
POSITION_TOL = 1e-3
"""Largest TCP position error [m] of a solution that counts."""


@dataclass(frozen=True)
class PlanarRegion:
    """The region of one robot model in its base frame (see the module docstring).

    Attributes:
        shoulder: ``(3,)`` shell centre in the base frame [m] (on joint 1's axis).
        r_min: Inner radius of the shell [m].
        r_max: Outer radius of the shell [m].
        z_band: Heights above the base [m] the region covers.
    """

    shoulder: np.ndarray
    r_min: float
    r_max: float
    z_band: tuple[float, float]


_CACHE: dict[tuple[Any, ...], PlanarRegion] = {}


def grasp_rotation(yaw: float, tilt: float) -> np.ndarray:
    """``R_BT = R_y(-tilt) R_z(yaw) R_x(pi)``: a grasp orientation in the sampled plane.

    The TCP points down, turned by ``yaw`` about the vertical, then its approach axis is
    tilted by ``tilt`` [rad] away from the base (towards ``+x``; negative: towards it).

    Args:
        yaw: Grasp yaw about the base's ``z`` axis [rad].
        tilt: Angle between the TCP's approach axis and straight down [rad].
    """
    c, s = np.cos(yaw), np.sin(yaw)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    ct, st = np.cos(-tilt), np.sin(-tilt)
    ry = np.array([[ct, 0.0, st], [0.0, 1.0, 0.0], [-st, 0.0, ct]])
    return ry @ rz @ np.diag([1.0, -1.0, -1.0])


def _model_key(robot: Any, q_min: np.ndarray, q_max: np.ndarray) -> tuple[Any, ...]:
    names = tuple(link.name for link in robot.links)
    return (names, tuple(np.round(q_min, 6)), tuple(np.round(q_max, 6)))


class _Solver:
    """Top-down IK of one robot model in its base frame, checked against the joint limits."""

    def __init__(self, robot: Any, q_min: np.ndarray, q_max: np.ndarray) -> None:
        self.model = robot.create_pinocchio_model()
        names = [link.name for link in robot.links]
        self.tcp = names.index(TCP_LINK)
        self.shoulder_index = names.index(SHOULDER_LINK)
        self.rest = np.asarray(robot.get_qpos()[0].cpu(), float).reshape(-1)
        self.mask = np.array([1] * ARM_DOF + [0] * (len(self.rest) - ARM_DOF), dtype=np.int32)
        self.q_min, self.q_max = q_min, q_max

    def shoulder(self) -> np.ndarray:
        """Joint 2's origin in the base frame [m] (it does not move with the joints)."""
        self.model.compute_forward_kinematics(np.zeros(len(self.rest)))
        return np.asarray(self.model.get_link_pose(self.shoulder_index).p, float)

    def solve(
        self, p: np.ndarray, rot: np.ndarray, seed: np.ndarray | None = None
    ) -> np.ndarray | None:
        """Joint positions putting the TCP at ``p`` [m] with orientation ``rot``, or ``None``.

        Args:
            p: ``(3,)`` TCP position in the base frame [m].
            rot: ``(3, 3)`` TCP orientation in the base frame (:func:`grasp_rotation`).
            seed: ``(7,)`` initial joints (a neighbouring sample's solution); the rest pose
                when ``None``.
        """
        import sapien

        start = self.rest.copy()
        if seed is not None:
            start[:ARM_DOF] = seed
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = rot, p
        qpos, ok, _ = self.model.compute_inverse_kinematics(
            self.tcp,
            sapien.Pose(pose),
            initial_qpos=start,
            active_qmask=self.mask,
            max_iterations=IK_ITERATIONS,
        )
        q = np.asarray(qpos, float)[:ARM_DOF]
        if not ok or np.any(q < self.q_min) or np.any(q > self.q_max):
            return None
        if abs(q[0]) > JOINT1_SPAN or not self._at(q, p):
            return None
        return q

    def _at(self, q: np.ndarray, p: np.ndarray) -> bool:
        full = self.rest.copy()
        full[:ARM_DOF] = q
        self.model.compute_forward_kinematics(full)
        tcp = np.asarray(self.model.get_link_pose(self.tcp).p, float)
        return float(np.linalg.norm(tcp - p)) <= POSITION_TOL


def planar_region(robot: Any, q_min: np.ndarray, q_max: np.ndarray) -> PlanarRegion:
    """The region of ``robot``'s model in its base frame, computed once per model.

    Args:
        robot: The ManiSkill articulation (``agent.robot``).
        q_min: ``(7,)`` lower joint limits [rad].
        q_max: ``(7,)`` upper joint limits [rad].

    Raises:
        GocError: No sample of the plane is reachable at every yaw (not a Panda-like arm).
    """
    key = _model_key(robot, q_min, q_max)
    region = _CACHE.get(key)
    if region is None:
        region = _CACHE[key] = _sample(_Solver(robot, q_min, q_max))
    return region


def _sample(solver: _Solver) -> PlanarRegion:
    """Sample the plane ahead of the base: per height and yaw, sweep ``rho`` both ways."""
    shoulder = solver.shoulder()
    zs = np.arange(Z_BAND[0], Z_BAND[1] + 1e-9, Z_STEP)
    rhos = np.arange(0.0, RHO_MAX + 1e-9, RHO_STEP)
    yaws = np.arange(YAWS) * (np.pi / YAWS)
    feasible = np.ones((len(zs), len(rhos)), dtype=bool)
    middle = int(np.argmin(np.abs(rhos - RHO_START)))
    for i, z in enumerate(zs):
        for yaw in yaws:
            some = np.zeros(len(rhos), dtype=bool)
            for tilt in TILTS:
                rot = grasp_rotation(yaw, tilt)
                ok = np.ones(len(rhos), dtype=bool)
                for sweep in (range(middle, len(rhos)), range(middle, -1, -1)):
                    _sweep(solver, z, rot, rhos, sweep, ok)
                some |= ok
            feasible[i] &= some
    best: tuple[int, np.ndarray, float, float] | None = None
    for drop in CENTRE_DROPS:
        centre = np.array([0.0, 0.0, shoulder[2] - drop])
        radii = np.hypot(rhos[None, :], zs[:, None] - centre[2])
        try:
            r_min, r_max = _longest_run(radii.ravel(), feasible.ravel())
        except GocError:
            continue
        covered = int(np.count_nonzero((radii >= r_min) & (radii <= r_max)))
        if best is None or covered > best[0]:
            best = (covered, centre, r_min, r_max)
    if best is None:
        raise GocError("no grasp pose of the arm's plane is reachable at every yaw")
    return PlanarRegion(best[1], best[2], best[3], Z_BAND)


def _sweep(
    solver: _Solver, z: float, rot: np.ndarray, rhos: np.ndarray, sweep: range, ok: np.ndarray
) -> None:
    """Solve along ``rhos[sweep]``, each from the last solution; clear ``ok`` where none.

    After :data:`MISSES` failures in a row the rest of the sweep counts as failed (beyond
    the edge of the reach no neighbour's solution is left to start from).
    """
    seed, misses = None, 0
    for k in sweep:
        if misses >= MISSES:
            ok[k] = False
            continue
        q = solver.solve(np.array([rhos[k], 0.0, z]), rot, seed)
        if q is None:
            ok[k], misses = False, misses + 1
        else:
            seed, misses = q, 0


def _longest_run(radii: np.ndarray, feasible: np.ndarray) -> tuple[float, float]:
    """``(r_min, r_max)`` [m]: the longest interval of radii holding only feasible samples.

    Samples are sorted by radius; the interval spans a run of feasible ones, shrunk by half
    the sampling step (the samples between do not vouch for more).

    Raises:
        GocError: No sample is feasible.
    """
    order = np.argsort(radii, kind="stable")
    r, ok = radii[order], feasible[order]
    best: tuple[float, float] | None = None
    start = None
    for i in range(len(r) + 1):
        if i < len(r) and ok[i]:
            start = i if start is None else start
            continue
        if start is not None:
            lo, hi = r[start], r[i - 1]
            if best is None or hi - lo > best[1] - best[0]:
                best = (lo, hi)
            start = None
    if best is None or best[1] - best[0] <= RHO_STEP:
        raise GocError("no grasp pose of the arm's plane is reachable at every yaw")
    return best[0] + RHO_STEP / 2.0, best[1] - RHO_STEP / 2.0


def ahead_bound(base_p: np.ndarray, base_r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The box ``(lower, upper)`` [m] of the half space ahead of a base, on one world axis.

    The world axis ``+-x`` or ``+-y`` closest to the base's ``x`` axis (at most 45 degrees
    off) bounds the box at the base's coordinate: ``e . (p - b) >= 0``.
    """
    ahead = np.asarray(base_r, float)[:, 0]
    axis = int(np.argmax(np.abs(ahead[:2])))
    lower, upper = np.full(3, -np.inf), np.full(3, np.inf)
    if ahead[axis] >= 0.0:
        lower[axis] = base_p[axis]
    else:
        upper[axis] = base_p[axis]
    return lower, upper


def panda_workspace(
    robot: Any, base_p: np.ndarray, base_r: np.ndarray, q_min: np.ndarray, q_max: np.ndarray
) -> Workspace:
    """The workspace of one Panda at its base pose (world frame).

    Args:
        robot: The ManiSkill articulation.
        base_p: ``(3,)`` base position in the world [m].
        base_r: ``(3, 3)`` base orientation ``R_WB``.
        q_min: ``(7,)`` lower joint limits [rad].
        q_max: ``(7,)`` upper joint limits [rad].
    """
    region = planar_region(robot, q_min, q_max)
    lower, upper = ahead_bound(base_p, base_r)
    lower[2] = base_p[2] + region.z_band[0]
    upper[2] = base_p[2] + region.z_band[1]
    centre = np.asarray(base_p, float) + np.asarray(base_r, float) @ region.shoulder
    return Workspace(
        centre=centre, r_min=region.r_min, r_max=region.r_max, lower=lower, upper=upper
    )


__all__ = ["PlanarRegion", "ahead_bound", "panda_workspace", "planar_region"]

"""Panda kinematics for the planner: forward kinematics and Jacobians from SAPIEN's pinocchio.

Frames: ``W`` the world, ``B`` an arm's base, ``L`` a link. SAPIEN's pinocchio model works in
``B``; :class:`PandaArm` returns everything in ``W``. For a point ``c`` fixed in link ``L``
(offset [m] in ``L``), the body Jacobian ``(J_v, J_w)`` of ``L`` gives the point's velocity
``v_W = R_WB R_BL (J_v - [c]_x J_w) qdot`` [m/s].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from goc_framework.model.geometry import quat_to_matrix

TCP_LINK = "panda_hand_tcp"
"""The link the planner's gripper position ``q_p`` refers to (between the fingertips)."""
ARM_DOF = 7
"""Arm joints (the two finger joints are not planned)."""


@dataclass(frozen=True)
class Sphere:
    """A collision sphere fixed to a link.

    Attributes:
        link: Link name.
        offset: ``(3,)`` centre in the link frame [m].
        radius: Radius [m].
    """

    link: str
    offset: tuple[float, float, float]
    radius: float


PANDA_SPHERES: tuple[Sphere, ...] = (
    Sphere("panda_link3", (0.0, 0.0, -0.06), 0.08),
    Sphere("panda_link4", (0.0, 0.0, 0.0), 0.08),
    Sphere("panda_link5", (0.0, 0.08, -0.16), 0.07),
    Sphere("panda_link5", (0.0, 0.0, 0.0), 0.07),
    Sphere("panda_link6", (0.0, 0.0, 0.0), 0.07),
    Sphere("panda_link7", (0.0, 0.0, 0.08), 0.07),
    Sphere("panda_hand", (0.0, 0.0, 0.04), 0.055),
)
"""A coarse sphere cover of the Panda from the elbow to the hand (the fingers excluded), for
the table and for the other arms."""

PANDA_BODY_SPHERES: tuple[Sphere, ...] = (
    *PANDA_SPHERES[:-1],
    Sphere("panda_hand", (0.0, -0.05, 0.03), 0.035),
    Sphere("panda_hand", (0.0, 0.0, 0.03), 0.035),
    Sphere("panda_hand", (0.0, 0.05, 0.03), 0.035),
)
"""The cover kept away from free bodies: the hand as three spheres along the palm instead of
one round the whole hand. The palm's lowest point is 3.8 cm above the TCP, so a gripper
reaching down to a cube may pass above its neighbours (cubes 6 cm apart, as ManiSkill's
StackPyramid-v1 lays them out); the single hand sphere reaches 8 mm above the TCP and kept
such a gripper 7 cm from every neighbour."""


def skew(c: np.ndarray) -> np.ndarray:
    """``[c]_x`` with ``[c]_x w = c x w``."""
    return np.array([[0.0, -c[2], c[1]], [c[2], 0.0, -c[0]], [-c[1], c[0], 0.0]])


@dataclass
class ArmState:
    """Kinematic quantities of one arm at one joint configuration (world frame).

    Attributes:
        qpos: ``(7,)`` arm joint positions [rad].
        tcp: ``(3,)`` TCP position [m].
        rot: ``(3, 3)`` TCP orientation ``R_WT``.
        jac: ``(6, 7)`` TCP Jacobian, linear rows then angular rows ([m/rad], [1]).
        spheres: ``(S, 3)`` collision sphere centres [m].
        sphere_jac: ``(S, 3, 7)`` their linear Jacobians [m/rad].
        body_spheres: ``(B, 3)`` centres of the cover kept from free bodies [m]
            (:data:`PANDA_BODY_SPHERES`); ``None``: that is ``spheres``.
        body_sphere_jac: ``(B, 3, 7)`` their linear Jacobians [m/rad].
    """

    qpos: np.ndarray
    tcp: np.ndarray
    rot: np.ndarray
    jac: np.ndarray
    spheres: np.ndarray
    sphere_jac: np.ndarray
    body_spheres: np.ndarray | None = None
    body_sphere_jac: np.ndarray | None = None


class PandaArm:
    """One Panda's kinematics (SAPIEN's bundled pinocchio), in the world frame.

    Args:
        robot: The ManiSkill articulation of the arm (``agent.robot``).
        spheres: Collision spheres for the table and the other arms.
        body_spheres: Collision spheres kept from free bodies.

    Raises:
        KeyError: A sphere names a link the robot does not have.
    """

    def __init__(
        self,
        robot: Any,
        spheres: tuple[Sphere, ...] = PANDA_SPHERES,
        body_spheres: tuple[Sphere, ...] = PANDA_BODY_SPHERES,
    ) -> None:
        self.model = robot.create_pinocchio_model()
        names = [link.name for link in robot.links]
        self.link_index = {n: i for i, n in enumerate(names)}
        self.tcp_index = self.link_index[TCP_LINK]
        self.spheres = spheres
        self.radii = np.array([s.radius for s in spheres])
        self.body_spheres = body_spheres
        self.body_radii = np.array([s.radius for s in body_spheres])
        self._covers = [
            ([self.link_index[s.link] for s in cover], np.array([s.offset for s in cover], float))
            for cover in (spheres, body_spheres)
        ]
        self.dof = len(robot.get_qpos()[0])
        lim = np.asarray(robot.get_qlimits()[0], float)[:ARM_DOF]
        self.q_min, self.q_max = lim[:, 0], lim[:, 1]
        pose = robot.pose
        self.base_p = np.asarray(pose.p, float).reshape(-1)[:3]
        self.base_r = quat_to_matrix(np.asarray(pose.q, float).reshape(-1)[:4])

    def _full(self, qpos: np.ndarray) -> np.ndarray:
        full = np.zeros(self.dof)
        full[:ARM_DOF] = qpos[:ARM_DOF]
        return full

    def _link(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        pose = self.model.get_link_pose(i)
        mat = np.asarray(pose.to_transformation_matrix(), float)
        return mat[:3, 3], mat[:3, :3]

    def _cover(
        self,
        full: np.ndarray,
        links: list[int],
        offsets: np.ndarray,
        cache: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]],
    ) -> tuple[np.ndarray, np.ndarray]:
        """Centres ``(S, 3)`` [m] and linear Jacobians ``(S, 3, 7)`` of one sphere cover.

        Call after ``compute_forward_kinematics(full)``; ``cache`` keeps each link's pose and
        local Jacobian across covers.
        """
        centres = np.zeros((len(links), 3))
        sjac = np.zeros((len(links), 3, ARM_DOF))
        for s, (i, c) in enumerate(zip(links, offsets, strict=True)):
            if i not in cache:
                lp, lr = self._link(i)
                lj = self.model.compute_single_link_local_jacobian(full, i)[:, :ARM_DOF]
                cache[i] = (lp, lr, lj)
            lp, lr, lj = cache[i]
            rwl = self.base_r @ lr
            centres[s] = self.base_p + self.base_r @ (lp + lr @ c)
            sjac[s] = rwl @ (lj[:3] - skew(c) @ lj[3:])
        return centres, sjac

    def state(self, qpos: np.ndarray) -> ArmState:
        """Forward kinematics and Jacobians at ``qpos`` (``(7,)`` or the full ``(9,)``)."""
        full = self._full(np.asarray(qpos, float))
        self.model.compute_forward_kinematics(full)
        p, r = self._link(self.tcp_index)
        jb = self.model.compute_single_link_local_jacobian(full, self.tcp_index)[:, :ARM_DOF]
        rw = self.base_r @ r
        jac = np.vstack([rw @ jb[:3], rw @ jb[3:]])
        cache: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        (centres, sjac), (body, bjac) = (self._cover(full, *c, cache) for c in self._covers)
        tcp = self.base_p + self.base_r @ p
        return ArmState(full[:ARM_DOF].copy(), tcp, rw, jac, centres, sjac, body, bjac)


def home_qpos(robot: Any, inset: float, height: float, start: np.ndarray) -> np.ndarray:
    """Joint positions putting the TCP ``inset`` [m] in front of the base, ``height`` [m] up.

    The TCP points down (top-down grasp, yaw along the base's ``x`` axis).

    Args:
        robot: The ManiSkill articulation.
        inset: Distance ahead of the base (its ``x`` axis) [m].
        height: Height above the base [m].
        start: ``(9,)`` initial guess (the rest pose).

    Returns:
        ``(9,)`` joint positions (fingers as in ``start``).

    Raises:
        GocError: IK did not converge.
    """
    import sapien

    from goc_framework.errors import GocError

    model = robot.create_pinocchio_model()
    names = [link.name for link in robot.links]
    target = sapien.Pose(p=[inset, 0.0, height], q=[0.0, 1.0, 0.0, 0.0])
    mask = np.array([1] * ARM_DOF + [0] * (len(start) - ARM_DOF), dtype=np.int32)
    qpos, ok, err = model.compute_inverse_kinematics(
        names.index(TCP_LINK),
        target,
        initial_qpos=np.asarray(start, float),
        active_qmask=mask,
        max_iterations=500,
    )
    if not ok:
        raise GocError(f"no IK solution for the home pose ({inset} m ahead, {height} m up): {err}")
    out = np.asarray(qpos, float)
    out[ARM_DOF:] = start[ARM_DOF:]
    return out

"""The joint-space tracking problem of the Panda arms: one QP per control period, all arms.

The planner commands task-space configurations ``q = (x, y, z, theta)`` per agent. Each
control period this QP turns the next one into joint displacements ``dq`` [rad] of all ``M``
arms at once (so arm-arm separation couples them):

    min  sum_j  w_p |J_v,j dq_j - e_p,j|^2 + w_o |J_w,j dq_j - e_o,j|^2
                + lam |dq_j|^2 + mu |q_j + dq_j - q_rest,j|^2
    s.t. max(q_min - q, -qd_max dt) <= dq_j <= min(q_max - q, qd_max dt)     (joint limits)
         z_s + J_z,s dq >= z_table + r_s + c_table                           (table, spheres)
         z_tcp + J_z,tcp dq >= z_table + c_tcp                               (table, TCP)
         n^T (J_s dq_a - J_t dq_b) >= r_s + r_t + c_arm - d_st               (arm a vs arm b)
         n^T J_s dq_j >= r_s + r_o + c_obj - d_so                            (arm j vs bodies)

with ``e_p = p_ref - p_tcp`` [m] and ``e_o = log(R_ref R^T)`` [rad] (world frame), each
truncated to its largest step (``max_step``, ``max_rot_step``). A separation
row whose right-hand side exceeds ``v_push dt`` (already too close) is capped there, so the QP
stays feasible and moves the pair apart at a bounded rate. The arm-arm rows are the
``pairs_per_arm_pair`` closest sphere pairs of every pair of arms, the body rows the
``body_pairs_per_arm`` closest (sphere, body) pairs of each arm (bodies as spheres, without
the ones an arm holds or reaches for); unused rows are inactive, so the QP's shape never
changes and the native solver is set up once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from goc_framework.errors import SolverError
from goc_maniskill.kinematics import ARM_DOF, ArmState

INACTIVE = -1e3
"""Lower bound of an unused inequality row (its row of G is zero) [m]."""


@dataclass(frozen=True)
class JointStepOptions:
    """Weights and margins of the joint-space step.

    Attributes:
        w_pos: Weight of the TCP position error [1/m^2].
        w_rot: Weight of the TCP orientation error [1/rad^2].
        damping: ``lam``, weight of ``|dq|^2`` [1/rad^2].
        posture: ``mu``, weight of the distance to the rest posture [1/rad^2].
        qd_max: Joint speed limit [rad/s].
        limit_margin: Distance kept from the joint limits [rad].
        table_z: Height of the table surface [m].
        table_clearance: ``c_table`` for the arm spheres [m].
        tcp_clearance: ``c_tcp``, lowest TCP height above the table [m].
        arm_clearance: ``c_arm`` between spheres of different arms [m].
        push_speed: ``v_push``, fastest separation of an already too close pair [m/s].
        activation: Pairs farther apart than ``r_s + r_t + c_arm + activation`` are ignored [m].
        pairs_per_arm_pair: Separation rows per pair of arms.
        body_clearance: ``c_obj`` between arm spheres and bodies [m].
        body_pairs_per_arm: Body rows per arm.
        max_step: Longest TCP position error tracked in one period [m].
        max_rot_step: Largest TCP orientation error tracked in one period [rad]: a wrist
            turning to a new grasp yaw turns at most ``max_rot_step / dt`` and never pulls
            the TCP off its path (an untruncated half-radian error outweighs 15 cm of
            position error at the default weights).
    """

    w_pos: float = 1.0
    w_rot: float = 0.05
    damping: float = 1e-3
    posture: float = 1e-6
    qd_max: float = 2.0
    limit_margin: float = 0.02
    table_z: float = 0.0
    table_clearance: float = 0.01
    tcp_clearance: float = 0.008
    arm_clearance: float = 0.02
    push_speed: float = 0.2
    activation: float = 0.1
    pairs_per_arm_pair: int = 6
    body_clearance: float = 0.005
    body_pairs_per_arm: int = 4
    max_step: float = 0.05
    max_rot_step: float = 0.08


@dataclass
class Bodies:
    """Free bodies the arms keep away from, as spheres.

    Attributes:
        centres: ``(K, 3)`` centres [m].
        radii: ``(K,)`` radii [m].
        ignore: ``(M, K)``: arm ``j`` may touch body ``k`` (it holds it or reaches for it).
        arm_radii: ``(B,)`` radii of the arms' body cover (:attr:`ArmState.body_spheres`)
            [m]; ``None``: the arms' main cover (``radii`` of :func:`build_joint_step`).
    """

    centres: np.ndarray
    radii: np.ndarray
    ignore: np.ndarray
    arm_radii: np.ndarray | None = None


@dataclass
class JointStepQP:
    """``min 1/2 x'Px + c'x  s.t.  h_l <= Gx <= h_u, x_l <= x <= x_u`` (dense, fixed shape)."""

    P: np.ndarray
    c: np.ndarray
    G: np.ndarray
    h_l: np.ndarray
    h_u: np.ndarray
    x_l: np.ndarray
    x_u: np.ndarray


def rotation_log(r: np.ndarray) -> np.ndarray:
    """Axis-angle vector ``w`` [rad] with ``exp([w]_x) = r``."""
    cos = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(cos))
    vee = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if angle < 1e-6:
        return 0.5 * vee
    if np.pi - angle < 1e-4:
        axis = np.sqrt(np.maximum((np.diag(r) + 1.0) / 2.0, 0.0))
        k = int(np.argmax(axis))
        signs = np.sign(r[k] + r[:, k])
        signs[k] = 1.0
        return angle * axis * signs
    return angle / (2.0 * np.sin(angle)) * vee


def num_rows(num_arms: int, num_spheres: int, opts: JointStepOptions) -> int:
    """Inequality rows of the QP for ``num_arms`` arms of ``num_spheres`` spheres each."""
    pairs = num_arms * (num_arms - 1) // 2
    per_arm = num_spheres + 1 + opts.body_pairs_per_arm
    return num_arms * per_arm + pairs * opts.pairs_per_arm_pair


def build_joint_step(
    arms: list[ArmState],
    radii: np.ndarray,
    targets: np.ndarray,
    target_rots: np.ndarray,
    limits: tuple[np.ndarray, np.ndarray],
    rest: np.ndarray,
    dt: float,
    opts: JointStepOptions,
    bodies: Bodies | None = None,
) -> JointStepQP:
    """Build the joint-space step (pure; see the module docstring).

    Args:
        arms: Kinematic state of every arm.
        radii: ``(S,)`` sphere radii [m] (the same cover on every arm).
        targets: ``(M, 3)`` TCP positions wanted at ``t + dt`` [m].
        target_rots: ``(M, 3, 3)`` TCP orientations wanted.
        limits: ``(q_min, q_max)``, each ``(7,)`` [rad].
        rest: ``(M, 7)`` rest postures [rad].
        dt: Control period [s].
        opts: Weights and margins.
        bodies: Bodies to keep away from (``None``: none).

    Returns:
        The QP in ``dq`` (``7 M`` variables, arm ``j`` at ``7j : 7j + 7``).
    """
    m, n = len(arms), ARM_DOF
    nv = m * n
    p_mat = np.zeros((nv, nv))
    c_vec = np.zeros(nv)
    x_l, x_u = np.zeros(nv), np.zeros(nv)
    q_min, q_max = limits
    for j, arm in enumerate(arms):
        sl = slice(j * n, (j + 1) * n)
        e_p = targets[j] - arm.tcp
        norm = float(np.linalg.norm(e_p))
        if norm > opts.max_step:
            e_p *= opts.max_step / norm
        e_o = rotation_log(target_rots[j] @ arm.rot.T)
        turn = float(np.linalg.norm(e_o))
        if turn > opts.max_rot_step:
            e_o *= opts.max_rot_step / turn
        jv, jw = arm.jac[:3], arm.jac[3:]
        p_mat[sl, sl] = 2.0 * (
            opts.w_pos * jv.T @ jv
            + opts.w_rot * jw.T @ jw
            + (opts.damping + opts.posture) * np.eye(n)
        )
        c_vec[sl] = -2.0 * (
            opts.w_pos * jv.T @ e_p + opts.w_rot * jw.T @ e_o + opts.posture * (rest[j] - arm.qpos)
        )
        step = opts.qd_max * dt
        x_l[sl] = np.maximum(q_min + opts.limit_margin - arm.qpos, -step)
        x_u[sl] = np.minimum(q_max - opts.limit_margin - arm.qpos, step)
        x_l[sl] = np.minimum(x_l[sl], 0.0)  # outside a limit: allowed to stay, not to go on
        x_u[sl] = np.maximum(x_u[sl], 0.0)
    g, h_l = _rows(arms, radii, dt, opts, bodies)
    return JointStepQP(p_mat, c_vec, g, h_l, np.full(len(h_l), -INACTIVE), x_l, x_u)


def _cap(rhs: float, dt: float, opts: JointStepOptions) -> float:
    return min(rhs, opts.push_speed * dt)


def _body_rows(
    g: np.ndarray,
    h_l: np.ndarray,
    row: int,
    j: int,
    arm: ArmState,
    radii: np.ndarray,
    bodies: Bodies | None,
    dt: float,
    opts: JointStepOptions,
) -> None:
    """Fill arm ``j``'s ``body_pairs_per_arm`` rows from ``row`` on (closest pairs first)."""
    if bodies is None or len(bodies.radii) == 0:
        return
    keep = ~np.asarray(bodies.ignore[j], bool)
    centres, body_r = bodies.centres[keep], bodies.radii[keep]
    if len(body_r) == 0:
        return
    if (
        bodies.arm_radii is not None
        and arm.body_spheres is not None
        and arm.body_sphere_jac is not None
    ):
        spheres, sphere_jac, radii = arm.body_spheres, arm.body_sphere_jac, bodies.arm_radii
    else:
        spheres, sphere_jac = arm.spheres, arm.sphere_jac
    diff = spheres[:, None, :] - centres[None, :, :]
    dist = np.linalg.norm(diff, axis=2)
    reach = radii.max() + body_r.max() + opts.body_clearance + opts.activation
    n = ARM_DOF
    for flat in np.argsort(dist, axis=None)[: opts.body_pairs_per_arm]:
        u, v = np.unravel_index(flat, dist.shape)
        d = float(dist[u, v])
        if 1e-9 < d < reach:
            g[row, j * n : (j + 1) * n] = (diff[u, v] / d) @ sphere_jac[u]
            h_l[row] = _cap(radii[u] + body_r[v] + opts.body_clearance - d, dt, opts)
        row += 1


def _rows(
    arms: list[ArmState],
    radii: np.ndarray,
    dt: float,
    opts: JointStepOptions,
    bodies: Bodies | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Table, body and arm-arm rows ``G dq >= h_l``."""
    m, n, s = len(arms), ARM_DOF, len(radii)
    g = np.zeros((num_rows(m, s, opts), m * n))
    h_l = np.full(g.shape[0], INACTIVE)
    row = 0
    for j, arm in enumerate(arms):
        sl = slice(j * n, (j + 1) * n)
        for k in range(s):
            g[row, sl] = arm.sphere_jac[k, 2]
            need = opts.table_z + radii[k] + opts.table_clearance - arm.spheres[k, 2]
            h_l[row] = _cap(need, dt, opts)
            row += 1
        g[row, sl] = arm.jac[2]
        h_l[row] = _cap(opts.table_z + opts.tcp_clearance - arm.tcp[2], dt, opts)
        row += 1
        _body_rows(g, h_l, row, j, arm, radii, bodies, dt, opts)
        row += opts.body_pairs_per_arm
    reach = 2 * radii.max() + opts.arm_clearance + opts.activation
    for a in range(m):
        for b in range(a + 1, m):
            diff = arms[a].spheres[:, None, :] - arms[b].spheres[None, :, :]
            dist = np.linalg.norm(diff, axis=2)
            order = np.argsort(dist, axis=None)[: opts.pairs_per_arm_pair]
            for flat in order:
                u, v = np.unravel_index(flat, dist.shape)
                d = float(dist[u, v])
                if d < reach and d > 1e-9:
                    normal = diff[u, v] / d
                    g[row, a * n : (a + 1) * n] = normal @ arms[a].sphere_jac[u]
                    g[row, b * n : (b + 1) * n] = -normal @ arms[b].sphere_jac[v]
                    need = radii[u] + radii[v] + opts.arm_clearance - d
                    h_l[row] = _cap(need, dt, opts)
                row += 1
            row += opts.pairs_per_arm_pair - len(order)
    return g, h_l


class JointStepSolver:
    """Solves :class:`JointStepQP` with ``piqp.DenseSolver``: set up once, then updated."""

    def __init__(self) -> None:
        self._solver: Any = None  # a piqp.DenseSolver (piqp has no type information)
        self._shape: tuple[int, int] | None = None

    def solve(self, qp: JointStepQP) -> np.ndarray:
        """The optimal ``dq``.

        Raises:
            SolverError: piqp did not solve the QP.
        """
        import piqp

        shape = qp.G.shape
        args = {
            "P": np.asfortranarray(qp.P),
            "c": qp.c,
            "G": np.asfortranarray(qp.G),
            "h_l": qp.h_l,
            "h_u": qp.h_u,
            "x_l": qp.x_l,
            "x_u": qp.x_u,
        }
        if self._solver is None or self._shape != shape:
            self._solver = piqp.DenseSolver()
            self._solver.settings.verbose = False
            self._solver.setup(**args)
            self._shape = shape
        else:
            self._solver.update(**args)
        status = self._solver.solve()
        if status != piqp.PIQP_SOLVED:
            raise SolverError(f"joint-space step: piqp returned {status}")
        return np.asarray(self._solver.result.x, float).copy()

"""The settings of a GoC-MPC cycle (``planner.*`` in the config), checked on construction."""

from __future__ import annotations

from dataclasses import dataclass

from goc_framework.interfaces.options import check_options

ASSIGNMENT_STRATEGIES = ("model", "exhaustive")
"""Valid ``assignment`` values (see :mod:`goc_framework.planning.assignment.search`)."""


@dataclass(frozen=True)
class CycleOptions:
    """Settings of the cycle.

    Attributes:
        cutoff: ``tau``: a node progresses when its crossing is at most this far [s].
        turn_speed: After a backtrack or a stop, an agent's spline leaves out its velocity
            across its new direction until that part is at most this [m/s].
        epsilon: ``epsilon`` of progression: a node's constraints must hold to this (on top
            of their own ``tol``; the default only absorbs rounding on exact bounds).
        backtrack_epsilon: ``epsilon`` of backtracking: a cut edge's constraint must be
            violated by at least this to send its source back into ``R``.
        horizon_steps: ``H``.
        horizon_dt: ``dt`` of the horizon [s].
        horizon_accel_weight: ``w_acc`` of the horizon's acceleration cost [s^4/m^2]; small,
            so the horizon follows the splines closely (it brakes where they stop).
        accel_weight: Weight of the acceleration cost in the timing problem.
        sync_gap: Minimum time between two agents' ordered waypoints (``E<=`` rows) [s].
        tau_min: Shortest segment [s].
        tau_max: Longest segment [s].
        v_max: Velocity limits of the horizon ``(x, y, z, theta)`` [m/s, rad/s].
        a_max: Acceleration limits of the horizon [m/s^2, rad/s^2].
        z_min: Lowest gripper height [m].
        min_distance: Minimum distance between grippers in the horizon [m].
        plan_tol_scale: Waypoints are planned with tolerances scaled by this.
        reassign_period: Re-run the assignment search at least every this many cycles.
        infeasible_patience: Give up after this many cycles without a feasible plan.
        return_home: Agents return to their start after their last node. Off, an agent
            without remaining nodes stays where it is, or backs off towards its start just
            far enough to keep the clearance from every other agent's remaining waypoint.
        clearance: ``c``: wait and park points keep ``max(c, min_distance)`` from the other
            agents' waypoints [m].
        max_keypoint_age: A keypoint whose estimate is older than this is unknown: no node
            progresses and no edge backtracks on a constraint that reads it (planning goes
            on with its last estimate) [s].
        approach_height: ``h``: grasp and release waypoints are approached and left
            vertically from ``h`` above them (0: straight lines) [m].
        grasp_settle: For this long after a grasp, the grasp offset follows the observed
            object while it moves with the gripper (fingers centre it, it slips); ``inf``:
            as long as it is held [s].
        theta_scale: Metres per radian of tilt in the waypoint objective [m/rad].
        assignment: Assignment search strategy: ``"model"`` or ``"exhaustive"``.
        solve_top: NLP solves per assignment search (``model`` strategy).
        balance: Weight of the longest agent path in the assignment score.
        hysteresis: Relative improvement needed to change the assignment.
    """

    cutoff: float = 0.2
    turn_speed: float = 0.02
    epsilon: float = 1e-9
    backtrack_epsilon: float = 0.005
    horizon_steps: int = 10
    horizon_dt: float = 0.05
    horizon_accel_weight: float = 1e-4
    accel_weight: float = 1.0
    sync_gap: float = 0.5
    tau_min: float = 0.05
    tau_max: float = 30.0
    v_max: tuple[float, ...] = (0.5, 0.5, 0.5, 1.5)
    a_max: tuple[float, ...] = (2.5, 2.5, 2.5, 8.0)
    z_min: float = 0.0
    min_distance: float = 0.08
    plan_tol_scale: float = 0.5
    reassign_period: int = 20
    infeasible_patience: int = 40
    return_home: bool = False
    clearance: float = 0.08
    max_keypoint_age: float = float("inf")
    approach_height: float = 0.0
    grasp_settle: float = 0.0
    theta_scale: float = 0.02
    assignment: str = "model"
    solve_top: int = 3
    balance: float = 0.5
    hysteresis: float = 0.02

    def __post_init__(self) -> None:
        check_options(
            self,
            one_of={"assignment": ASSIGNMENT_STRATEGIES},
            positive=(
                "cutoff",
                "horizon_dt",
                "accel_weight",
                "tau_min",
                "tau_max",
                "plan_tol_scale",
            ),
            nonnegative=(
                "turn_speed",
                "min_distance",
                "clearance",
                "horizon_accel_weight",
                "sync_gap",
            ),
            counts=("horizon_steps", "reassign_period", "infeasible_patience", "solve_top"),
            vectors={"v_max": 4, "a_max": 4},
        )

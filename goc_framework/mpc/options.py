"""The settings of a GoC-MPC cycle (``planner.*`` in the config), checked on construction."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from goc_framework.errors import ConfigError
from goc_framework.interfaces.options import check_options

ASSIGNMENT_STRATEGIES = ("model", "exhaustive")
"""Valid ``assignment`` values (see :mod:`goc_framework.planning.assignment.search`)."""
COUNTS = ("horizon_steps", "reassign_period", "infeasible_patience", "solve_top")
"""The integer options (counts)."""
MAX_COUNT = 10_000
"""Largest valid ``horizon_steps``, ``reassign_period``, ``infeasible_patience`` and
``solve_top`` (a larger horizon only costs memory and time; the others never need it)."""

SEARCH_WORKERS = (0, 1, "auto")
"""Valid ``search_workers`` values."""
DEFAULT_CYCLE_BUDGET = 0.025
"""``cycle_budget`` [s]: three quarters of a 30 Hz camera frame (33 ms), which leaves room
for what the budget does not bound (the incumbent's own solves, a step dearer than its
estimate). Half a frame (0.015 s) kept searches from finishing between events at (8, 4)
and (20, 6) on a loaded 2-core machine (makespan 6-19 % longer)."""


@dataclass(frozen=True)
class CycleOptions:
    """Settings of the cycle.

    Every option is checked on construction (a :class:`~goc_framework.errors.ConfigError`
    naming ``planner.NAME``, its range and the value): the ``float`` options are finite
    numbers and the ``int`` options integers; their ranges are given below (``> 0``,
    ``>= 0``, ``in [0, 1]``, counts in ``[1, MAX_COUNT]``, :data:`MAX_COUNT`), and
    ``tau_min <= tau_max``.

    Attributes:
        cutoff: ``tau``: a node progresses when its crossing is at most this far [s]; > 0.
        turn_speed: After a backtrack or a stop, an agent's spline leaves out its velocity
            across its new direction until that part is at most this [m/s]; >= 0.
        epsilon: ``epsilon`` of progression: a node's constraints must hold to this (on top
            of their own ``tol``; the default only absorbs rounding on exact bounds); >= 0.
        backtrack_epsilon: ``epsilon`` of backtracking: a cut edge's constraint must be
            violated by at least this to send its source back into ``R``; >= 0.
        horizon_steps: ``H``; in ``[1, MAX_COUNT]``.
        horizon_dt: ``dt`` of the horizon [s]; > 0.
        horizon_accel_weight: ``w_acc`` of the horizon's acceleration cost [s^4/m^2]; small,
            so the horizon follows the splines closely (it brakes where they stop); >= 0.
        accel_weight: Weight of the acceleration cost in the timing problem; > 0.
        sync_gap: Minimum time between two agents' ordered waypoints (``E<=`` rows) [s];
            >= 0.
        tau_min: Shortest segment [s]; > 0 and at most ``tau_max``.
        tau_max: Longest segment [s]; > 0.
        v_max: Velocity limits of the horizon ``(x, y, z, theta)`` [m/s, rad/s]; 4 positive
            finite numbers.
        a_max: Acceleration limits of the horizon [m/s^2, rad/s^2]; 4 positive finite
            numbers.
        z_min: Lowest gripper height [m]; finite.
        min_distance: Minimum distance between grippers in the horizon [m]; >= 0.
        plan_tol_scale: Waypoints are planned with tolerances scaled by this; > 0.
        reassign_period: Re-run the assignment search at least every this many cycles; in
            ``[1, MAX_COUNT]``.
        infeasible_patience: Give up after this many cycles without a feasible plan; in
            ``[1, MAX_COUNT]``.
        return_home: Agents return to their start after their last node. Off, an agent
            without remaining nodes stays where it is, or backs off towards its start just
            far enough to keep the clearance from every other agent's remaining waypoint.
            ``true`` or ``false``.
        clearance: ``c``: wait and park points keep ``max(c, min_distance)`` from the other
            agents' waypoints [m]; >= 0.
        max_keypoint_age: A keypoint whose estimate is older than this is unknown: no node
            progresses and no edge backtracks on a constraint that reads it (planning goes
            on with its last estimate) [s]; >= 0, ``inf`` (the default): no limit.
        approach_height: ``h``: grasp and release waypoints are approached and left
            vertically from ``h`` above them (0: straight lines) [m]; >= 0.
        grasp_settle: For this long after a grasp, the grasp offset follows the observed
            object while it moves with the gripper (fingers centre it, it slips); ``inf``:
            as long as it is held [s]; >= 0 or ``inf``.
        theta_scale: Metres per radian of tilt in the waypoint objective [m/rad]; > 0.
        assignment: Assignment search strategy: ``"model"`` or ``"exhaustive"``.
        solve_top: NLP solves per assignment search (``model`` strategy); in
            ``[1, MAX_COUNT]``.
        balance: Weight of the longest agent path in the assignment score; >= 0.
        hysteresis: Relative improvement needed to change the assignment (a fraction of the
            incumbent's score); in ``[0, 1]``.
        cycle_budget: CPU time a cycle may spend [s]: the assignment search works in the
            time the cycle's own solves leave of it and goes on in the next cycles (the
            incumbent assignment drives the agents meanwhile; see
            :mod:`goc_framework.planning.assignment.search`). ``None`` (``null``): every
            search runs to its end in the cycle that starts it, and the decisions do not
            depend on the machine's speed. A finite number > 0 or ``None``.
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
    cycle_budget: float | None = DEFAULT_CYCLE_BUDGET
    search_workers: int | str = 0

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
                "theta_scale",
            ),
            nonnegative=(
                "turn_speed",
                "min_distance",
                "clearance",
                "horizon_accel_weight",
                "sync_gap",
                "epsilon",
                "backtrack_epsilon",
                "approach_height",
                "balance",
            ),
            finite=("z_min",),
            unit=("hysteresis",),
            nonnegative_or_inf=("max_keypoint_age", "grasp_settle"),
            counts=COUNTS,
            at_most=dict.fromkeys(COUNTS, MAX_COUNT),
            vectors={"v_max": 4, "a_max": 4},
            ordered=(("tau_min", "tau_max"),),
        )
        budget = self.cycle_budget
        if budget is not None and not (
            isinstance(budget, int | float)
            and not isinstance(budget, bool)
            and math.isfinite(budget)
            and budget > 0
        ):
            raise ConfigError(
                f"planner.cycle_budget={budget!r}; valid: a finite number > 0 [s], "
                "or null (every search runs to its end in one cycle)"
            )
        workers = self.search_workers
        if not (workers == "auto" or (type(workers) is int and workers in SEARCH_WORKERS)):
            raise ConfigError(
                f"planner.search_workers={workers!r}; valid: "
                f"{', '.join(repr(v) for v in SEARCH_WORKERS)} "
                "(more than one worker is not supported)"
            )

    @property
    def workers(self) -> int:
        """The search workers this episode runs: 0 without a budget; see ``search_workers``."""
        if self.cycle_budget is None:
            return 0
        if self.search_workers == "auto":
            return 1 if available_cores() >= 2 else 0
        return int(self.search_workers)


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity, else ``os.cpu_count()``)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1

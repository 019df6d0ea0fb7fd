"""Slot 3 of a cycle (Algorithm 1, lines 21-26): track the splines over a short horizon.

The splines (lines 21-23) stop at each agent's first node still in ``R``; agents stopped by
progression or waiting inside a blocker's clearance are held where they are (or hold).
:func:`horizon_stage` tracks them over ``H`` steps of ``dt`` and returns the world's command
with the plan to warm-start the next cycle's horizon from.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from goc_framework.interfaces.world import Command, Observation
from goc_framework.mpc.options import CycleOptions
from goc_framework.planning.agent_rows import WAIT, AgentRow
from goc_framework.planning.problems.horizon import (
    HorizonLimits,
    build_horizon_problem,
    pairs_in_range,
)
from goc_framework.planning.slots import HorizonSolver, TimingSolution
from goc_framework.planning.splines import HermiteSpline, at_rest, horizon_reference


@dataclass(frozen=True)
class Tracked:
    """What slot 3 did in one cycle.

    Attributes:
        command: The world's command.
        previous: The horizon plan to warm-start the next cycle from (``None`` after a
            failed solve).
        failures: ``("horizon",)`` when the solve failed.
    """

    command: Command
    previous: np.ndarray | None
    failures: tuple[str, ...]


def hold_times(
    rows: Sequence[AgentRow], splines: Sequence[HermiteSpline], remaining: set[str]
) -> list[float]:
    """Per agent, the arrival time at its first node still in ``R`` (``inf`` if none) [s].

    The horizon's reference stops there: an agent does not run past a node before the node
    progresses (a pass-through reference would let the horizon cut the corner).
    """
    out = []
    for row, spline in zip(rows, splines, strict=True):
        i = next((i for i, k in enumerate(row.keys) if k == WAIT or k in remaining), None)
        out.append(float(spline.knot_times[i + 1]) if i is not None else np.inf)
    return out


def references(
    rows: Sequence[AgentRow],
    timing: TimingSolution,
    q: np.ndarray,
    stopped: set[int],
    waiting: Mapping[int, tuple[str, np.ndarray]],
    remaining: set[str],
) -> tuple[list[HermiteSpline], list[float]]:
    """Lines 21-23: per agent, its spline and the time its reference stops [s].

    An agent in ``stopped`` rests where it is (``q_j``), one in ``waiting`` (and not stopped)
    where it holds; both for ever.
    """
    splines = [
        HermiteSpline(row.points, v, tau)
        for row, v, tau in zip(rows, timing.velocities, timing.taus, strict=True)
    ]
    hold = hold_times(rows, splines, remaining)
    for j in stopped:
        splines[j], hold[j] = at_rest(q[j]), np.inf
    for j, (_, point) in waiting.items():
        if j not in stopped:
            splines[j], hold[j] = at_rest(point), np.inf
    return splines, hold


def limits(opts: CycleOptions) -> tuple[np.ndarray, np.ndarray]:
    """The box ``(lower, upper)`` of the horizon's positions: ``z >= z_min``, ``|theta| <= pi``."""
    lower = np.array([-np.inf, -np.inf, opts.z_min, -np.pi])
    upper = np.array([np.inf, np.inf, np.inf, np.pi])
    return lower, upper


def horizon_stage(
    obs: Observation,
    splines: Sequence[HermiteSpline],
    hold: Sequence[float],
    previous: np.ndarray | None,
    closed: np.ndarray,
    opts: CycleOptions,
    solver: HorizonSolver,
) -> Tracked:
    """Lines 24-26: track the splines over ``H`` steps.

    When the solve fails the command is the reference, clipped to the box (:func:`limits`).

    Args:
        obs: The observation.
        splines: Per agent, its spline.
        hold: Per agent, when its reference stops [s].
        previous: The previous cycle's horizon plan (warm start), if any.
        closed: ``(M,)`` the gripper commands.
        opts: The cycle's settings.
        solver: Slot 3 backend.
    """
    dt, steps, min_distance = opts.horizon_dt, opts.horizon_steps, opts.min_distance
    ref_pos, ref_vel = horizon_reference(splines, hold, steps, dt)
    lower, upper = limits(opts)
    v_max = np.asarray(opts.v_max, float)
    qd0 = np.clip(np.asarray(obs.qd, float), -v_max, v_max)
    q0 = np.asarray(obs.q, float)
    problem = build_horizon_problem(
        q0,
        qd0,
        ref_pos,
        ref_vel,
        dt,
        HorizonLimits(v_max, np.asarray(opts.a_max, float), lower, upper, min_distance),
        previous=previous,
        pairs=pairs_in_range(q0, v_max, dt, steps, min_distance),
        w_acc=opts.horizon_accel_weight,
    )
    sol = solver.solve(problem)
    if sol.success:
        return Tracked(Command(dt, sol.positions, sol.velocities, closed), sol.positions, ())
    command = Command(dt, np.clip(ref_pos, lower, upper), ref_vel, closed)
    return Tracked(command, None, ("horizon",))


def hold_command(obs: Observation, opts: CycleOptions, closed: np.ndarray) -> Command:
    """Hold every agent where it is for ``H`` steps."""
    h, dt = opts.horizon_steps, opts.horizon_dt
    q = np.repeat(np.asarray(obs.q, float)[None], h, axis=0)
    return Command(dt, q, np.zeros_like(q), closed)

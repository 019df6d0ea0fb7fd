"""Slot 2 of a cycle (Algorithm 1, lines 11-12): one timed spline per agent through its row.

:func:`timing_stage` builds the timing problem of the agents' rows
(:func:`~goc_framework.planning.agent_rows.plan_rows`), warm-started from the previous
cycle's arrival times, solves it and returns the solution with the new arrival times.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from goc_framework.mpc.options import CycleOptions
from goc_framework.planning.agent_rows import AgentRow, RowPlan, warm_taus
from goc_framework.planning.problems.timing import TimingProblem
from goc_framework.planning.slots import TimingSolution, TimingSolver
from goc_framework.planning.traversal import AgentPaths

Arrivals = dict[tuple[int, str], float]
"""``(agent, key)`` -> planned arrival time [s]."""


@dataclass(frozen=True)
class Timed:
    """What slot 2 did in one cycle.

    Attributes:
        timing: The solution: per agent its segment durations ``tau`` [s] and velocities.
        arrivals: The planned arrival time at every point of every row [s] (the next
            cycle's warm start).
        failures: ``("timing",)`` when the solve failed.
    """

    timing: TimingSolution
    arrivals: Arrivals
    failures: tuple[str, ...]


def shifted(
    knots: Sequence[Sequence[int]], rows: Sequence[tuple[int, int, int, int]]
) -> np.ndarray:
    """``E<=`` / ``E=`` rows ``(j_a, l_a, j_b, l_b)`` with node indices moved to spline knots.

    Returns:
        ``(n, 4)`` integer rows ``(j_a, knots[j_a][l_a], j_b, knots[j_b][l_b])``.
    """
    out = [(ja, knots[ja][la], jb, knots[jb][lb]) for ja, la, jb, lb in rows]
    return np.asarray(out, int).reshape(-1, 4)


def timing_problem(
    plan: RowPlan,
    paths: AgentPaths,
    t: float,
    arrivals: Mapping[tuple[int, str], float],
    opts: CycleOptions,
) -> TimingProblem:
    """The timing problem of the rows: their points, stops and sync rows.

    It is warm-started from the previous ``arrivals``
    (:func:`~goc_framework.planning.agent_rows.warm_taus`).
    """
    rows = plan.rows
    knots = [row.knots for row in rows]
    return TimingProblem(
        points=tuple(row.points for row in rows),
        v0=plan.v0,
        stops=tuple(np.asarray(row.stops, bool) for row in rows),
        le=shifted(knots, paths.le),
        eq=shifted(knots, paths.eq),
        gap=opts.sync_gap,
        accel_weight=opts.accel_weight,
        dim_weights=np.array([1.0, 1.0, 1.0, opts.theta_scale**2]),
        tau_min=opts.tau_min,
        tau_max=opts.tau_max,
        tau_init=warm_taus(t, rows, arrivals, opts.accel_weight, opts.tau_min, opts.tau_max),
        v_max=np.asarray(opts.v_max, float),
        a_max=np.asarray(opts.a_max, float),
    )


def arrival_times(t: float, rows: Sequence[AgentRow], taus: Sequence[np.ndarray]) -> Arrivals:
    """``t`` plus the cumulative durations: when each agent reaches each point of its row [s]."""
    return {
        (j, k): t + float(dt)
        for j, row in enumerate(rows)
        for k, dt in zip(row.keys, np.cumsum(taus[j]), strict=True)
    }


def timing_stage(
    plan: RowPlan,
    paths: AgentPaths,
    t: float,
    arrivals: Mapping[tuple[int, str], float],
    opts: CycleOptions,
    solver: TimingSolver,
) -> Timed:
    """Lines 11-12: time every agent's row.

    Args:
        plan: The rows (:func:`~goc_framework.planning.agent_rows.plan_rows`).
        paths: The candidate's traversal (its ``E<=`` and ``E=`` rows).
        t: The observation's time [s].
        arrivals: The arrival times the previous cycle planned [s].
        opts: The cycle's settings.
        solver: Slot 2 backend.
    """
    sol = solver.solve(timing_problem(plan, paths, t, arrivals, opts))
    failures = () if sol.success else ("timing",)
    return Timed(sol, arrival_times(t, plan.rows, sol.taus), failures)

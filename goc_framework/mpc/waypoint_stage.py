"""Slot 1 of a cycle (Algorithm 1, lines 7-10): the assignment and its waypoints.

:func:`waypoint_stage` asks the :class:`~goc_framework.mpc.search_schedule.SearchSchedule`
for the candidate to follow and returns what the cycle's state becomes with it
(:class:`WaypointStage`): the candidate adopted, or, without a feasible one, the previous
plan kept while it still fits ``R`` until the patience runs out. A remaining node that pins
a point outside the reach of every agent allowed to do it
(:func:`~goc_framework.planning.assignment.reachability.unreachable_pin`) ends the episode
at once as infeasible, naming the node and the agents.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from goc_framework.interfaces.events import Infeasible, Reassign
from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import TaskGraph
from goc_framework.mpc.search_schedule import Incumbent, SearchHook, SearchSchedule
from goc_framework.planning.assignment.candidates import (
    Candidate,
    WaypointContext,
    candidate,
    solve_from,
)
from goc_framework.planning.assignment.reachability import Pin, PinMonitor, unreachable_pin
from goc_framework.planning.problems.waypoint import WaypointOptions


class StateView(Protocol):
    """The pieces of the episode's state slot 1 reads (an ``EpisodeState`` has them)."""

    remaining: set[str]
    assign: tuple[int, ...]
    offsets: dict[str, np.ndarray]
    cand: Candidate | None
    warm: dict[tuple[int, str], np.ndarray]
    epoch: int
    infeasible_cycles: int
    searched_once: bool
    status: str
    reason: str


@dataclass(frozen=True)
class WaypointStage:
    """What slot 1 did in one cycle.

    Attributes:
        cand: The candidate the cycle follows (``None``: it holds still).
        adopt: The candidate that becomes the incumbent, if any.
        solves: Waypoint NLP solves in the cycle.
        events: A :class:`~goc_framework.interfaces.events.Reassign` or an
            :class:`~goc_framework.interfaces.events.Infeasible`, if either happened.
        failures: ``("waypoint",)`` when there was no feasible candidate.
        infeasible_cycles: Cycles in a row without a feasible candidate.
        searched_once: A search has chosen before.
        status: The controller's status after the stage.
        reason: Why it gave up, when it did.
    """

    cand: Candidate | None
    adopt: Candidate | None
    solves: int
    events: tuple[Reassign | Infeasible, ...]
    failures: tuple[str, ...]
    infeasible_cycles: int
    searched_once: bool
    status: str
    reason: str


def waypoint_context(
    plan_task: TaskGraph, state: StateView, obs: Observation, options: WaypointOptions
) -> WaypointContext:
    """The data of the cycle's waypoint problems: ``R`` in topological order, ``q``, keypoints."""
    remaining = tuple(v for v in plan_task.order if v in state.remaining)
    q0 = np.asarray(obs.q, float)
    return WaypointContext(plan_task, remaining, q0, obs.keypoints, state.offsets, options)


def waypoint_stage(
    schedule: SearchSchedule,
    ctx: WaypointContext,
    state: StateView,
    t: float,
    patience: int,
    cpu0: float,
    on_search: SearchHook | None,
    pins: PinMonitor | None = None,
) -> WaypointStage:
    """Lines 7-10: the candidate to follow this cycle.

    Args:
        schedule: The episode's search schedule.
        ctx: This cycle's problem data (:func:`waypoint_context`).
        state: The episode's state (read only).
        t: The observation's time [s].
        patience: Cycles without a feasible candidate before the controller gives up.
        cpu0: The CPU clock's reading when the cycle began [s].
        on_search: Called when a search finishes.
        pins: The episode's pin check (checks again only when its inputs changed); ``None``:
            :func:`~goc_framework.planning.assignment.reachability.unreachable_pin` itself.
    """
    check = unreachable_pin if pins is None else pins.check
    pin = check(ctx.task, ctx.remaining, state.assign, ctx.keypoints, ctx.offsets)
    if pin is not None:
        return _unreachable(ctx, state, pin, t)
    inc = Incumbent(state.assign, state.cand, state.warm, state.epoch)
    planned = schedule.plan(ctx, inc, cpu0, on_search)
    best = planned.best
    if best is None:
        return _failure(schedule, ctx, state, t, patience, planned.solves)
    moved = best.assign != state.assign and state.searched_once
    events = (Reassign(from_=list(state.assign), to=list(best.assign), t=t),) if moved else ()
    return WaypointStage(
        best, best, planned.solves, events, (), 0, True, state.status, state.reason
    )


def _unreachable(ctx: WaypointContext, state: StateView, pin: Pin, t: float) -> WaypointStage:
    """Give up at once: a remaining node pins a point no allowed agent reaches."""
    reason = pin.describe(ctx.task)
    events = (Infeasible(reason=reason, t=t, node=pin.node, agents=list(pin.agents)),)
    n = state.infeasible_cycles + 1
    return WaypointStage(
        None, None, 0, events, ("waypoint",), n, state.searched_once, "infeasible", reason
    )


def _failure(
    schedule: SearchSchedule,
    ctx: WaypointContext,
    state: StateView,
    t: float,
    patience: int,
    solves: int,
) -> WaypointStage:
    """Keep the previous plan when it still fits ``R``; give up after ``patience`` cycles."""
    n = state.infeasible_cycles + 1
    if n >= patience:
        reason = (
            f"no feasible assignment for {n} cycles (remaining nodes: {', '.join(ctx.remaining)})"
        )
        events = (Infeasible(reason=reason, t=t),)
        return WaypointStage(
            None, None, solves, events, ("waypoint",), n, state.searched_once, "infeasible", reason
        )
    kept = state.cand
    fallback = (
        kept if kept is not None and set(kept.problem.paths.order) == state.remaining else None
    )
    if fallback is None:
        fallback = candidate(ctx, state.assign)
        if fallback is not None:
            w0 = fallback.problem.w_guess
            fallback.solution = solve_from(
                schedule.solver, fallback.problem, w0, None, schedule.candidate_limits
            )
    return WaypointStage(
        fallback,
        None,
        solves,
        (),
        ("waypoint",),
        n,
        state.searched_once,
        state.status,
        state.reason,
    )

"""One GoC-MPC cycle (paper Algorithm 1).

:meth:`GocMpc.step` reads as Algorithm 1: backtrack on violated cut edges (lines 1-6,
:func:`~goc_framework.mpc.phases.backtrack`), solve the waypoints and assignment on the
subgraph of the remaining nodes ``R`` (lines 7-10, slot 1,
:func:`~goc_framework.mpc.waypoint_stage.waypoint_stage`), time one spline per agent through
its row of waypoints (lines 11-12, slot 2, :func:`~goc_framework.planning.agent_rows.plan_rows`
and :func:`~goc_framework.mpc.timing_stage.timing_stage`), progress next nodes whose crossing
is within the cutoff and whose constraints hold (lines 13-20,
:func:`~goc_framework.mpc.phases.progress`), and track the splines over a short horizon
(lines 21-26, slot 3, :func:`~goc_framework.mpc.horizon_stage.horizon_stage`).

Each stage returns a value; the state between cycles
(:class:`~goc_framework.mpc.episode_state.EpisodeState`) takes them through its ``apply_*``
commands, the search across cycles is the
:class:`~goc_framework.mpc.search_schedule.SearchSchedule`, and the cycle's record is built
from the stages' values at the end (:func:`~goc_framework.mpc.laps.cycle_record`).
"""

from __future__ import annotations

import logging

import numpy as np

from goc_framework.errors import GocError
from goc_framework.interfaces.events import Event
from goc_framework.interfaces.planner import SYSTEM_CLOCKS, Clocks, CycleOutput, Stamp, stamp
from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import TaskGraph
from goc_framework.mpc import progression
from goc_framework.mpc.episode_state import EpisodeState
from goc_framework.mpc.horizon_stage import hold_command, horizon_stage, references
from goc_framework.mpc.laps import Lap, cycle_record, lap
from goc_framework.mpc.options import CycleOptions
from goc_framework.mpc.phases import Graph, backtrack, progress
from goc_framework.mpc.search_schedule import CANDIDATE_LIMITS, SearchHook, SearchSchedule
from goc_framework.mpc.search_worker import SearchWorker
from goc_framework.mpc.timing_stage import Timed, timing_stage
from goc_framework.mpc.waypoint_stage import WaypointStage, waypoint_context, waypoint_stage
from goc_framework.planning.agent_rows import RowPlan, RowSettings, plan_rows, still_lifting
from goc_framework.planning.assignment.candidates import Candidate, SearchOptions, free_subtasks
from goc_framework.planning.assignment.reachability import PinMonitor
from goc_framework.planning.assignment.search import SearchJob, StepCosts, model_first, search
from goc_framework.planning.observed import KeypointMemory
from goc_framework.planning.problems.waypoint import WaypointOptions, tightened
from goc_framework.planning.slots import HorizonSolver, TimingSolver, WaypointSolver

__all__ = ["FIRST_SEARCH_MAX", "GocMpc"]

FIRST_SEARCH_MAX = 100
"""With a budget, ``reset`` runs the whole first search while the free subtasks times the
agents are at most this ((15, 4): 60; (20, 6): 120); beyond, the cost model's plan alone.
A first plan of the cost model's alone made makespans up to 10 % longer at (11, 2) and
(5, 4), the search's choice coming cycles later."""

log = logging.getLogger(__name__)


class GocMpc:
    """The GoC-MPC controller: Algorithm 1 over the state of one episode.

    Args:
        task: The task graph.
        waypoint_solver: Slot 1 backend.
        timing_solver: Slot 2 backend.
        horizon_solver: Slot 3 backend.
        options: Cycle settings.
        clocks: What the cycle measures its stages, its budget's use and its solves'
            deadlines with (default: :data:`~goc_framework.interfaces.planner.SYSTEM_CLOCKS`);
            tests hand virtual clocks.
    """

    def __init__(
        self,
        task: TaskGraph,
        waypoint_solver: WaypointSolver,
        timing_solver: TimingSolver,
        horizon_solver: HorizonSolver,
        options: CycleOptions | None = None,
        clocks: Clocks | None = None,
    ) -> None:
        self.task = task
        self.opts = options or CycleOptions()
        self.clocks = SYSTEM_CLOCKS if clocks is None else clocks
        """The wall and CPU clocks of every measurement (stages, budget, deadlines)."""
        self.plan_task = tightened(task, self.opts.plan_tol_scale)
        self.waypoint_solver = waypoint_solver
        self.timing_solver = timing_solver
        self.horizon_solver = horizon_solver
        self.wp_options = WaypointOptions(theta_scale=self.opts.theta_scale, z_min=self.opts.z_min)
        self.search_options = SearchOptions(
            strategy=self.opts.assignment,
            solve_top=self.opts.solve_top,
            balance=self.opts.balance,
            hysteresis=self.opts.hysteresis,
        )
        self.graph = Graph.of(task)
        self.on_search: SearchHook | None = None
        """Called after every assignment search (for measurements; not on the hot path)."""

    def reset(self, obs: Observation) -> None:
        """Start a new episode from the first observation.

        With a budget, the first plan is made here (:meth:`_first_plan`): the whole first
        search for small teams, else the cost model's best assignment solved once
        (:func:`~goc_framework.planning.assignment.search.model_first`), the first cycle
        starting the full search (in the worker, or within the cycles' budget) while the
        agents already follow it. Without a budget the first cycle searches to the end.
        A previous episode's search worker is stopped first.
        """
        self.close()
        state = EpisodeState.start(self.task, obs)
        opts, costs, searched = self.opts, StepCosts(), -1
        self.row_settings = RowSettings(
            gripper_nodes=self.graph.gripper_nodes,
            approach_height=opts.approach_height,
            clearance=self.clearance_m,
            return_home=opts.return_home,
            turn_speed=opts.turn_speed,
            bases=tuple(a.base for a in self.task.agents),
            home=state.home,
        )
        if opts.cycle_budget is not None:
            searched = self._first_plan(state, obs, costs)
        self.state = state
        self.pins = PinMonitor()
        """The episode's unreachable-node check (run again when its inputs change)."""
        worker = self._worker() if opts.workers else None
        self.schedule = SearchSchedule(
            self.waypoint_solver,
            self.search_options,
            opts.cycle_budget,
            opts.reassign_period,
            self.clocks.cpu,
            costs,
            searched,
            worker,
        )

    def _worker(self) -> SearchWorker | None:
        """The episode's search worker (``search_workers=auto``: none if it cannot start).

        Raises:
            GocError: ``search_workers=1`` and the worker cannot start.
        """
        try:
            return SearchWorker(self.waypoint_solver, self.search_options, CANDIDATE_LIMITS)
        except GocError as exc:
            if self.opts.search_workers != "auto":
                raise
            log.warning("%s: the assignment search runs in the cycles", exc)
            return None

    def close(self) -> None:
        """Stop the episode's search worker, if any (``reset`` and the episode's end do)."""
        schedule: SearchSchedule | None = getattr(self, "schedule", None)
        if schedule is not None:
            schedule.close()

    def _first_plan(self, state: EpisodeState, obs: Observation, costs: StepCosts) -> int:
        """The first assignment and its waypoints, adopted; the solves teach ``costs``.

        Up to :data:`FIRST_SEARCH_MAX` free subtasks times agents the whole first search
        runs here (0.1 s of CPU at (11, 4)); beyond, the cost model's best assignment is
        solved once (:func:`model_first`) and the first cycle starts the search while the
        agents follow it (the whole search took 8.9 s at (50, 10)).

        Returns:
            The ``R`` epoch the search was made for, or ``-1`` when the first cycle starts
            one (after the cost model's plan, or when nothing feasible was found).
        """
        ctx = waypoint_context(
            self.plan_task, state, state.observe(obs, self.task), self.wp_options
        )
        free, _ = free_subtasks(ctx.task, ctx.remaining)
        args = (ctx, self.waypoint_solver, state.assign, state.warm, self.search_options, costs)
        if self.task.num_agents * len(free) <= FIRST_SEARCH_MAX:
            best, _ = search(*args, self.clocks.cpu)
            searched = state.epoch
        else:
            best = model_first(*args, self.clocks.cpu, CANDIDATE_LIMITS)
            searched = -1
        if best is None:
            return -1
        state.adopt(best)
        state.searched_once = True
        return searched

    def step(self, obs: Observation) -> CycleOutput:
        """Run one cycle on an observation and return the command and its record.

        The record holds the wall and CPU time of each slot and of the whole cycle.
        """
        state, opts, clocks, task = self.state, self.opts, self.clocks, self.task
        start = stamp(clocks)
        obs = state.observe(obs, task)
        back = backtrack(task, state.remaining, state.assign, obs, state.offsets, opts)  # 1-6
        state.apply_backtrack(back, still_lifting(obs.q, state.last_gripper, opts.approach_height))
        if not state.remaining:
            closed = progression.grippers_closed(task, state.remaining, state.assign)
            record = cycle_record(obs.t, {}, state.assign, (), back.events, (), 0)
            return CycleOutput(hold_command(obs, opts, closed), record)
        t0 = stamp(clocks)
        ctx = waypoint_context(self.plan_task, state, obs, self.wp_options)
        slot1 = waypoint_stage(  # lines 7-10
            self.schedule,
            ctx,
            state,
            obs.t,
            opts.infeasible_patience,
            start[1],
            self.on_search,
            self.pins,
        )
        assign = state.assign
        state.apply_waypoints(slot1)
        waypoint = lap(t0, clocks)
        if slot1.cand is not None:
            return self._follow(
                obs, slot1.cand, start, waypoint, (*back.events, *slot1.events), slot1
            )
        laps = {"waypoint": waypoint, "total": lap(start, clocks)}
        closed = progression.grippers_closed(task, state.remaining, state.assign)
        events = (*back.events, *slot1.events)
        record = cycle_record(
            obs.t, laps, assign, state.ordered(task), events, slot1.failures, slot1.solves
        )
        return CycleOutput(hold_command(obs, opts, closed), record)

    def _follow(
        self,
        obs: Observation,
        cand: Candidate,
        start: Stamp,
        waypoint: Lap,
        events: tuple[Event, ...],
        slot1: WaypointStage,
    ) -> CycleOutput:
        """Lines 11-26: time the rows of ``cand``, progress, and track the splines."""
        state, opts, clocks, task = self.state, self.opts, self.clocks, self.task
        t0 = stamp(clocks)
        plan, timed = self._solve_timing(obs, cand)  # lines 11-12
        state.apply_timing(plan, timed)
        timing = lap(t0, clocks)
        done = progress(self.graph, state, obs, cand, plan.rows, timed.timing, opts)  # 13-20
        state.apply_progress(done)
        splines, hold = references(  # lines 21-23
            plan.rows, timed.timing, obs.q, done.stopped, state.waiting, state.remaining
        )
        t0 = stamp(clocks)
        closed = progression.grippers_closed(task, state.remaining, state.assign)
        tracked = horizon_stage(  # lines 24-26
            obs, splines, hold, state.previous_horizon, closed, opts, self.horizon_solver
        )
        state.apply_horizon(tracked)
        horizon = lap(t0, clocks)
        laps = {"waypoint": waypoint, "timing": timing, "horizon": horizon}
        laps["total"] = lap(start, clocks)
        self.schedule.costs.record("rest", timing[1] + horizon[1])
        failures = (*slot1.failures, *timed.failures, *tracked.failures)
        remaining = state.ordered(task)
        record = cycle_record(
            obs.t, laps, state.assign, remaining, (*events, *done.events), failures, slot1.solves
        )
        return CycleOutput(tracked.command, record)

    def _solve_timing(self, obs: Observation, cand: Candidate) -> tuple[RowPlan, Timed]:
        """Lines 11-12: every agent's row through the waypoints of ``cand``, and its timing."""
        s = self.state
        plan = plan_rows(
            obs.q, obs.qd, cand, s.waiting, s.turning, s.last_gripper, self.row_settings
        )
        return plan, timing_stage(
            plan, cand.paths, obs.t, s.arrivals, self.opts, self.timing_solver
        )

    # -- the episode's state, for callers that inspect it ---------------------------------
    @property
    def done(self) -> bool:
        """Whether the episode is over for the planner (finished or given up)."""
        return self.state.status != "running"

    @property
    def status(self) -> str:
        """``"running"``, ``"done"`` or ``"infeasible"``."""
        return self.state.status

    @property
    def reason(self) -> str:
        """Why the controller gave up, when it did."""
        return self.state.reason

    @property
    def remaining(self) -> set[str]:
        """``R``, the nodes not yet complete."""
        return self.state.remaining

    @property
    def assign(self) -> tuple[int, ...]:
        """The incumbent assignment (subtask -> agent)."""
        return self.state.assign

    @property
    def cand(self) -> Candidate | None:
        """The incumbent's candidate."""
        return self.state.cand

    @property
    def memory(self) -> KeypointMemory:
        """The keypoints last seen."""
        return self.state.memory

    @property
    def offsets(self) -> dict[str, np.ndarray]:
        """Keypoint -> grasp offset [m]."""
        return self.state.offsets

    @property
    def waiting(self) -> dict[int, tuple[str, np.ndarray]]:
        """Agent -> (the node it waits for, the point where it holds)."""
        return self.state.waiting

    @property
    def job(self) -> SearchJob | None:
        """The assignment search at work, if any."""
        return self.schedule.job

    @property
    def clearance_m(self) -> float:
        """Distance wait and park points keep from other agents' waypoints [m]."""
        return max(self.opts.clearance, self.opts.min_distance)

    def gripper_closed(self) -> np.ndarray:
        """Closed for the agents inside a grasp-to-release interval or holding at the end.

        See :func:`~goc_framework.mpc.progression.grippers_closed`.
        """
        return progression.grippers_closed(self.task, self.state.remaining, self.state.assign)

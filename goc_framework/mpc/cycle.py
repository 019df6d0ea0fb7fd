"""One GoC-MPC cycle (paper Algorithm 1) and the state it carries between cycles.

:meth:`GocMpc.step` reads as Algorithm 1: backtrack on violated cut edges (lines 1-6),
solve the waypoints and assignment on the subgraph of the remaining nodes ``R`` (lines
7-10, slot 1), time one spline per agent through its row of waypoints (lines 11-12, slot
2), progress next nodes whose crossing is within the cutoff and whose constraints hold
(lines 13-20), and track the splines over a short horizon (lines 21-26, slot 3).

The state between cycles: ``R``, the assignment and its candidate (warm starts, problem
structure reused while ``R`` and the assignment hold), grasp offsets, the points waiting
agents hold, the agents turning after a backtrack or a stop, and the previous arrival times
and horizon (warm starts of slots 2 and 3). Methods that change it are commands named for
what they do; the geometry of a row is pure (:mod:`goc_framework.planning.agent_rows`).

It is one module of over 500 lines because it is the controller's state between cycles and
the stages of Algorithm 1 that read and update it; the pure pieces live in
:mod:`~goc_framework.mpc.progression`, :mod:`~goc_framework.planning.agent_rows` and
:mod:`~goc_framework.planning.splines`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from goc_framework.interfaces.events import Infeasible, Progress, Reassign
from goc_framework.interfaces.planner import SYSTEM_CLOCKS, Clocks, CycleOutput, CycleRecord, stamp
from goc_framework.interfaces.world import Command, Observation
from goc_framework.model.graph import TaskGraph
from goc_framework.mpc import progression
from goc_framework.mpc.options import CycleOptions
from goc_framework.planning.agent_rows import (
    HOME,
    PARK,
    WAIT,
    AgentRow,
    WaitPoint,
    agent_row,
    park_point,
    turn_split,
    wait_point,
    warm_taus,
)
from goc_framework.planning.approach import lift_point
from goc_framework.planning.assignment.search import (
    STEP_KINDS,
    Candidate,
    SearchJob,
    SearchOptions,
    StepCosts,
    WaypointContext,
    candidate,
    search,
    solve_candidate,
)
from goc_framework.planning.observed import KeypointMemory
from goc_framework.planning.problems.horizon import (
    HorizonLimits,
    build_horizon_problem,
    pairs_in_range,
)
from goc_framework.planning.problems.timing import TimingProblem
from goc_framework.planning.problems.waypoint import WaypointOptions, tightened
from goc_framework.planning.slots import HorizonSolver, TimingSolution, TimingSolver, WaypointSolver
from goc_framework.planning.splines import HermiteSpline, at_rest, horizon_reference

__all__ = ["HOME", "PARK", "WAIT", "CycleOptions", "GocMpc", "SearchHook"]

SearchHook = Callable[
    [WaypointContext, tuple[int, ...], dict[tuple[int, str], np.ndarray], Candidate | None], None
]
"""``hook(ctx, incumbent, warm, chosen)`` after an assignment search."""

STARVED_CYCLES = 10
"""After this many cycles without a search step, one step runs whatever the budget says:
where the cycle's own solves fill the budget (large teams on a slow or loaded machine), the
search still goes on, one step every this many cycles."""

log = logging.getLogger(__name__)


class GocMpc:
    """The GoC-MPC controller: Algorithm 1 with its state between cycles.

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
        self.on_search: SearchHook | None = None
        """Called after every assignment search (for measurements; not on the hot path)."""
        self.preds: dict[str, list[str]] = {v: [] for v in task.nodes}
        for e in task.edges:
            self.preds[e.target].append(e.source)
        self.gripper_nodes = frozenset(v for v, n in task.nodes.items() if n.gripper is not None)

    # -- state --------------------------------------------------------------------------
    def reset(self, obs: Observation) -> None:
        """Start a new episode from the first observation."""
        self.remaining: set[str] = set(self.task.nodes)
        self.assign: tuple[int, ...] = tuple(
            k % self.task.num_agents for k in range(len(self.task.subtasks))
        )
        self.home = np.asarray(obs.q, dtype=float).copy()
        self.memory = KeypointMemory(self.task)
        self.offsets: dict[str, np.ndarray] = {}
        self.settling: progression.Settling = {}
        self.last_gripper: dict[int, np.ndarray] = {}
        self.waiting: dict[int, tuple[str, np.ndarray]] = {}
        """Agent -> (the node it waits for, the point where it began to wait)."""
        self.cand: Candidate | None = None
        self.warm: dict[tuple[int, str], np.ndarray] = {}
        self.arrivals: dict[tuple[int, str], float] = {}
        self.turning: set[int] = set()
        self.previous_horizon: np.ndarray | None = None
        self.need_search = True
        self.job: SearchJob | None = None
        self.step_costs = StepCosts()
        """Measured CPU time of each kind of search step, and of a cycle's ``rest`` (timing
        and horizon), for the budget."""
        self._cycle_cpu0 = 0.0
        self._warned_starved = False
        self.cycles_since_search = 0
        self.infeasible_cycles = 0
        self.searched_once = False
        self.status = "running"
        self.reason = ""
        if self.opts.cycle_budget is not None:
            self._first_plan(obs)

    def _first_plan(self, obs: Observation) -> None:
        """The first assignment and its waypoints, searched to the end before the first cycle.

        With a budget, cycles leave the search what their own solves do not use; before
        the first there is no plan to follow meanwhile, so :meth:`reset` makes it (a robot
        loop calls ``reset`` before it starts; the episode reports its time, not a cycle).
        The first cycle then starts from it as from any earlier cycle's plan.
        """
        obs = self._predict_held(self.memory.complete(obs))
        ctx = self._context(obs)
        best, _ = search(
            ctx,
            self.waypoint_solver,
            self.assign,
            self.warm,
            self.search_options,
            self.step_costs,  # its steps teach the budget their cost
            self.clocks.cpu,
        )
        if best is not None:
            self._adopt(best)
            self.searched_once = True
            self.need_search = False

    @property
    def done(self) -> bool:
        """Whether the episode is over for the planner (finished or given up)."""
        return self.status != "running"

    @property
    def clearance_m(self) -> float:
        """Distance wait and park points keep from other agents' waypoints [m]."""
        return max(self.opts.clearance, self.opts.min_distance)

    @property
    def ordered_remaining(self) -> tuple[str, ...]:
        """``R`` in topological order."""
        return tuple(v for v in self.task.order if v in self.remaining)

    # -- Algorithm 1 ----------------------------------------------------------------------
    def step(self, obs: Observation) -> CycleOutput:
        """Run one cycle on an observation and return the command and its record.

        The record holds the wall and CPU time (:meth:`CycleRecord.stop`) of each slot and
        of the whole cycle.
        """
        clocks = self.clocks
        start = stamp(clocks)
        self._cycle_cpu0 = start[1]
        obs = self._predict_held(self.memory.complete(obs))
        progression.settle_offsets(obs, self.offsets, self.settling)
        rec = CycleRecord(t=obs.t, times={}, assign=self.assign, remaining=())
        self._backtrack(obs, rec)  # lines 1-6
        self._end_lifts(obs)
        if not self.remaining:
            self.status, rec.remaining = "done", ()
            return CycleOutput(self._hold_command(obs), rec)
        t0 = stamp(clocks)
        cand = self._solve_waypoints(obs, rec)  # lines 7-10
        rec.stop("waypoint", t0, clocks)
        if cand is None:
            rec.stop("total", start, clocks)
            rec.remaining = self.ordered_remaining
            return CycleOutput(self._hold_command(obs), rec)
        t0 = stamp(clocks)
        rows, timing = self._solve_timing(obs, cand, rec)  # lines 11-12
        rec.stop("timing", t0, clocks)
        splines = [  # lines 21-23
            HermiteSpline(row.points, v, tau)
            for row, v, tau in zip(rows, timing.velocities, timing.taus, strict=True)
        ]
        stopped = self._progress(obs, cand, rows, timing, rec)  # lines 13-20
        if not self.remaining:
            self.status = "done"
        hold = self._hold_times(rows, splines)
        for j in stopped:
            splines[j], hold[j] = at_rest(obs.q[j]), np.inf
        for j, (_, point) in self.waiting.items():
            if j not in stopped:  # held where it began to wait (see _hold_waits)
                splines[j], hold[j] = at_rest(point), np.inf
        t0 = stamp(clocks)
        command = self._solve_horizon(obs, splines, hold, rec)  # lines 24-26
        rec.stop("horizon", t0, clocks)
        rec.stop("total", start, clocks)
        self.step_costs.record("rest", rec.cpu["timing"] + rec.cpu["horizon"])
        rec.assign, rec.remaining = self.assign, self.ordered_remaining
        return CycleOutput(command, rec)

    # -- backtracking and progression -------------------------------------------------------
    def _backtrack(self, obs: Observation, rec: CycleRecord) -> None:
        """Lines 1-6: while a cut-edge constraint is violated, its source returns to ``R``."""
        while (
            ev := progression.first_violated_cut_edge(
                self.task,
                self.remaining,
                self.assign,
                obs,
                self.offsets,
                self.opts.backtrack_epsilon,
                self.opts.max_keypoint_age,
            )
        ) is not None:
            self.remaining.add(ev.node)
            self.need_search = True
            self.turning.update(ev.agents)
            rec.events.append(ev)

    def _progress(
        self,
        obs: Observation,
        cand: Candidate,
        rows: list[AgentRow],
        timing: TimingSolution,
        rec: CycleRecord,
    ) -> set[int]:
        """Lines 13-20: progress a next node whose crossing is within the cutoff and holds.

        Every agent acting at the node must have it next and reach it within ``cutoff``,
        and the node must have no remaining predecessor.

        Returns:
            The agents that just progressed a node passed at rest: they stop where they are
            (their splines were about to stop them at its waypoint, which they need no
            longer reach) and turn towards their next point (:meth:`_end_turns`).
        """
        stopped: set[int] = set()
        for v in dict.fromkeys(p[0] for p in cand.paths.paths if p):  # agent order: reproducible
            acting = cand.actors[v]
            if any(rows[j].keys[0] != v or timing.taus[j][0] > self.opts.cutoff for j in acting):
                continue
            if any(u in self.remaining for u in self.preds[v]) or not self._node_holds(v, obs):
                continue
            self.remaining.discard(v)
            self.need_search = True
            if self._passed_at_rest(v, cand):
                stopped.update(acting)
            if v in self.gripper_nodes:
                self.last_gripper.update({j: np.asarray(obs.q[j], float).copy() for j in acting})
            progression.record_grasp(
                self.task, v, self.assign, obs, self.offsets, self.settling, self.opts.grasp_settle
            )
            rec.events.append(Progress(node=v, agents=list(acting), t=obs.t))
        self.turning |= stopped
        return stopped

    def _node_holds(self, node_id: str, obs: Observation) -> bool:
        return progression.node_holds(
            self.task,
            node_id,
            self.assign,
            obs,
            self.offsets,
            self.opts.epsilon,
            self.opts.max_keypoint_age,
        )

    def _predict_held(self, obs: Observation) -> Observation:
        """Held keypoints not observed this cycle move with their gripper.

        :meth:`~goc_framework.planning.observed.KeypointMemory.carry` with the holders of the
        hold edges out of completed nodes.
        """
        if self.memory.fresh >= obs.keypoints.keys() and obs.tool_rotations is None:
            return obs
        held = progression.holders(self.task, self.remaining, self.assign)
        return self.memory.carry(obs, held, self.offsets)

    # -- slot 1 ------------------------------------------------------------------------------
    def _context(self, obs: Observation) -> WaypointContext:
        return WaypointContext(
            self.plan_task,
            self.ordered_remaining,
            np.asarray(obs.q, float),
            obs.keypoints,
            self.offsets,
            self.wp_options,
        )

    def _solve_waypoints(self, obs: Observation, rec: CycleRecord) -> Candidate | None:
        """Lines 7-10: the assignment and its waypoints; adopts them and their warm start.

        The incumbent assignment's problem is solved every cycle: built anew after an
        event (``R`` changed) and at the periodic re-search every ``reassign_period``
        cycles, refreshed in place and re-solved warm in between. Those cycles start an
        assignment search (:class:`~goc_framework.planning.assignment.search.SearchJob`),
        which works within :attr:`CycleOptions.cycle_budget` and goes on in the next cycles
        until it is done (an event meanwhile starts the next search once it is); its choice
        replaces the incumbent when it is better. While the
        incumbent has no feasible plan the search works past the budget until it has one
        (the greedy assignment of its cost model, solved first; without a budget it runs
        to its end).
        """
        ctx = self._context(obs)
        self.cycles_since_search += 1
        # an event while a search works does not throw its work away: the search goes on
        # (on the new R, see SearchJob._candidate) and the next one starts when it is done
        fresh = self.job is None and (
            self.need_search or self.cycles_since_search >= self.opts.reassign_period
        )
        if fresh:
            self.job = SearchJob(
                ctx,
                self.assign,
                self.search_options,
                self.waypoint_solver,
                warm_by_node=self.opts.cycle_budget is not None,
            )
            self.need_search, self.cycles_since_search = False, 0
            main = self._built_incumbent(ctx)
        else:
            main = self._refreshed_candidate(ctx)
            main = self._built_incumbent(ctx) if main is None else self._resolved(main)
        rec.solves = int(main is not None)
        feasible = main is not None and np.isfinite(main.cost)
        best = main if feasible else None
        if self.job is not None:
            best = self._search_step(ctx, main, rec, need_plan=not feasible) or best
        if best is None:
            return self._waypoint_failure(ctx, obs, rec)
        self.infeasible_cycles = 0
        if best.assign != self.assign and self.searched_once:
            rec.events.append(Reassign(from_=list(self.assign), to=list(best.assign), t=obs.t))
        self.searched_once = True
        self._adopt(best)
        return best

    def _adopt(self, best: Candidate) -> None:
        """Make ``best`` the incumbent: its assignment, its plan and the next warm start."""
        self.assign, self.cand = best.assign, best
        self.warm = {
            key: best.problem.waypoint(best.solution.w, *key).copy() for key in best.problem.index
        }  # type: ignore[union-attr]

    def _built_incumbent(self, ctx: WaypointContext) -> Candidate | None:
        """The incumbent's candidate built from ``ctx`` and solved warm.

        ``None`` when the assignment has no hold order. Its build time teaches the budget
        what a search step that builds costs (its warm solve is no guide to a candidate's).
        """
        t0 = self.clocks.cpu()
        main = candidate(ctx, self.assign)
        t1 = self.clocks.cpu()
        if main is None:
            return None
        solve_candidate(main, self.waypoint_solver, self.warm)
        self.step_costs.record("build", t1 - t0)
        return main

    def _resolved(self, main: Candidate) -> Candidate:
        """``main`` re-solved warm; a failed iterate does not replace its previous plan."""
        kept = main.solution  # the previous plan, when main is the kept candidate
        solve_candidate(main, self.waypoint_solver, self.warm)
        if not np.isfinite(main.cost):
            main.solution = kept
            main = Candidate(main.assign, main.actors, main.paths, main.problem, main.remaining)
        return main

    def _search_step(
        self, ctx: WaypointContext, main: Candidate | None, rec: CycleRecord, need_plan: bool
    ) -> Candidate | None:
        """Work on the assignment search.

        Args:
            ctx: This cycle's problem data.
            main: The incumbent's candidate solved this cycle.
            rec: The cycle's record (its ``solves`` count the search's).
            need_plan: ``main`` has no feasible plan: work until there is one.

        Returns:
            The search's choice when it finishes in this cycle; else, with ``need_plan``,
            its best feasible candidate so far (``None`` if none).
        """
        job = self.job
        assert job is not None
        job.update(ctx, main, self.warm, built_now=self.cycles_since_search == 0)
        job.wants_plan = need_plan and self.opts.cycle_budget is not None
        starved = job.cycles_idle >= STARVED_CYCLES
        if starved and not self._warned_starved:
            self._warned_starved = True
            log.warning(
                "the assignment search had no step for %d cycles: planner.cycle_budget=%s s "
                "leaves no room for one (steps cost about %s); one step runs every %d cycles",
                job.cycles_idle,
                self.opts.cycle_budget,
                {k: round(self.step_costs.estimate(k), 4) for k in STEP_KINDS},
                STARVED_CYCLES,
            )
        planless = job if need_plan else None
        allow, deadline = self._leave(planless, starved)
        job.run(allow, self.step_costs, deadline, self.clocks.cpu)
        rec.solves += job.solves
        if not job.done:
            return job.provisional() if need_plan else None
        self.job = None
        if self.on_search is not None:
            self.on_search(ctx, self.assign, self.warm, job.result)
        return job.result

    def _leave(
        self, planless: SearchJob | None, starved: bool = False
    ) -> tuple[Callable[[str], bool], Callable[[], float | None]]:
        """``(allow, deadline)``: what the search may do in what is left of the budget.

        ``allow(kind)``: a step fits when ``c + e_kind + e_rest <= B``, ``c`` the CPU time
        the cycle has used so far, ``e`` the
        :class:`~goc_framework.planning.assignment.search.StepCosts` estimates of the step
        and of the timing and horizon solves still to come, ``B`` the budget [s].
        ``deadline()``: a candidate's solve stops at ``cpu0 + B - e_rest`` [s, a reading of
        :attr:`clocks`' CPU clock; ``cpu0`` when the cycle began], so that a solve admitted
        on its estimate that runs longer (one whose NLP cannot be satisfied runs every
        iteration) stops at the budget's end and resumes in a later cycle. CPU times are
        read from :attr:`clocks` (``time.thread_time`` by default).

        Without a budget every step fits and no solve stops; so while ``planless`` (a job
        whose agents have no feasible plan) has found none. A ``starved`` job (no step for
        :data:`STARVED_CYCLES` cycles) gets its first step regardless, solved to its end.
        """
        budget = self.opts.cycle_budget
        costs, cpu0, cpu = self.step_costs, self._cycle_cpu0, self.clocks.cpu
        free, unbounded = [starved], [budget is None]

        def allow(kind: str) -> bool:
            if budget is None or (planless is not None and planless.provisional() is None):
                unbounded[0] = True
                return True
            unbounded[0] = free[0]
            if free[0]:
                free[0] = False
                return True
            used = cpu() - cpu0
            return used + costs.estimate(kind) + costs.estimate("rest") <= budget

        def deadline() -> float | None:
            if unbounded[0] or budget is None:
                return None
            return cpu0 + budget - costs.estimate("rest")

        return allow, deadline

    def _refreshed_candidate(self, ctx: WaypointContext) -> Candidate | None:
        """The previous cycle's candidate, refreshed in place, when its structure still holds.

        The structure (``R``, the assignment, the grasp offsets) changes only at events,
        which trigger a search; in between only ``q0`` and the keypoints change.
        """
        cand = self.cand
        if cand is None or cand.assign != self.assign or cand.remaining != ctx.remaining:
            return None
        cand.problem.refresh(ctx.q0, ctx.keypoints)
        return cand

    def _waypoint_failure(
        self, ctx: WaypointContext, obs: Observation, rec: CycleRecord
    ) -> Candidate | None:
        """Keep the previous plan when it still fits ``R``; give up after the patience."""
        rec.failures.append("waypoint")
        self.infeasible_cycles += 1
        self.need_search = True
        if self.infeasible_cycles >= self.opts.infeasible_patience:
            self.status = "infeasible"
            self.reason = (
                f"no feasible assignment for {self.infeasible_cycles} cycles "
                f"(remaining nodes: {', '.join(self.ordered_remaining)})"
            )
            rec.events.append(Infeasible(reason=self.reason, t=obs.t))
            return None
        fallback = (
            self.cand
            if self.cand is not None and set(self.cand.problem.paths.order) == self.remaining
            else None
        )
        if fallback is None:
            fallback = candidate(ctx, self.assign)
            if fallback is not None:
                fallback.solution = self.waypoint_solver.solve(
                    fallback.problem, fallback.problem.w_guess
                )
        return fallback

    # -- slot 2 ------------------------------------------------------------------------------
    def _agent_rows(
        self, obs: Observation, cand: Candidate, waits: list[WaitPoint | None] | None = None
    ) -> list[AgentRow]:
        """Per agent, its row of spline points (an :class:`AgentRow`).

        A node whose waypoint is where the agent already is
        (:data:`~goc_framework.planning.agent_rows.STILL`) is passed at rest. An agent whose
        next node waits for another agent's node (an ``E<=`` row into it) first goes to a
        wait point on its straight approach (:meth:`_wait_points`) and holds there (where it
        began to wait, :meth:`_hold_waits`, when it is already inside the clearance). After
        its last node an agent returns home (``return_home``) or parks
        (:func:`~goc_framework.planning.agent_rows.park_point`). With ``approach_height > 0``
        grasp and release waypoints are approached and left vertically.

        Args:
            obs: The observation.
            cand: The candidate whose waypoints the rows pass.
            waits: :meth:`_wait_points` of this cycle (computed when not given).
        """
        assert cand.solution is not None
        wps = cand.problem.waypoints(cand.solution.w)
        q = np.asarray(obs.q, float)
        waits = self._wait_points(obs, cand) if waits is None else waits
        rows = []
        for j, path in enumerate(cand.paths.paths):
            rows.append(
                agent_row(
                    q[j],
                    path,
                    wps[j],
                    [self._passed_at_rest(v, cand) for v in path],
                    self.gripper_nodes,
                    self._wait_at(j, waits[j]),
                    self._tail(j, q[j], wps),
                    self.opts.approach_height,
                    self.last_gripper.get(j),
                )
            )
        return rows

    def _end_lifts(self, obs: Observation) -> None:
        """Forget an agent's last gripper node once it has risen from it or moved away.

        The lift after a gripper node (:func:`~goc_framework.planning.approach.lift_point`)
        is one rise; an agent that later comes down near that node again (a cube placed
        within a few centimetres of where it was picked up) goes on to its next point
        instead of rising once more.
        """
        for j in list(self.last_gripper):
            q = np.asarray(obs.q[j], float)
            if lift_point(q, self.last_gripper[j], self.opts.approach_height) is None:
                del self.last_gripper[j]

    def _passed_at_rest(self, v: str, cand: Candidate) -> bool:
        """Whether node ``v`` is a stop: it acts with the gripper or several agents meet there."""
        return v in self.gripper_nodes or len(cand.actors[v]) > 1

    def _wait_points(self, obs: Observation, cand: Candidate) -> list[WaitPoint | None]:
        """Per agent, :func:`~goc_framework.planning.agent_rows.wait_point` before its first node.

        The blockers are the waypoints of the ``E<=`` rows into the agent's first node.
        """
        assert cand.solution is not None
        w, paths = cand.solution.w, cand.problem.paths.paths

        def waypoint(j: int, i: int) -> np.ndarray:
            return np.asarray(cand.problem.waypoint(w, j, paths[j][i]), float)

        q = np.asarray(obs.q, float)
        out: list[WaitPoint | None] = []
        for j in range(len(paths)):
            le = cand.paths.le
            blockers = [waypoint(ja, la)[:3] for ja, la, jb, lb in le if jb == j and lb == 0]
            if not blockers:
                out.append(None)
                continue
            out.append(wait_point(q[j], waypoint(j, 0), blockers, self.clearance_m))
        return out

    def _hold_waits(self, waits: list[WaitPoint | None], cand: Candidate) -> None:
        """Update :attr:`waiting`: where each agent inside a blocker's clearance holds.

        An agent already inside the clearance waits where it was when it began to wait for
        its first node, not wherever it is now, and the horizon holds it exactly there: a
        wait point that moved with the agent, or a slow spline back to it, would not hold it
        against a world's drift (an arm sagging under its load would sink on). Agents that
        wait outside the clearance, or not at all, are dropped.
        """
        for j, (wait, path) in enumerate(zip(waits, cand.paths.paths, strict=True)):
            if wait is None or not wait.inside:
                self.waiting.pop(j, None)
                continue
            node_id = path[0] if path else ""
            held = self.waiting.get(j)
            if held is None or held[0] != node_id:
                self.waiting[j] = (node_id, self._retreat(j, wait.point, cand))

    def _retreat(self, j: int, point: np.ndarray, cand: Candidate) -> np.ndarray:
        """Where agent ``j``, inside a blocker's clearance at ``point``, holds while it waits.

        Where it is, in a world of points (``approach_height`` 0). In a world of bodies an arm
        waiting there stands in the way of the one it waits for (it holds a cube low beside
        the goal the other must place on), so it backs off to the first point clear of the
        other agents' remaining waypoints (:func:`~goc_framework.planning.agent_rows.
        park_point`) on the way from ``point`` towards ``r = point + c u``: ``u`` the
        horizontal direction from the nearest of those waypoints to the agent's base (to its
        start when the task gives no base), ``c`` the clearance [m]; where it is when that
        way is never clear.
        """
        if self.opts.approach_height <= 0.0:
            return point
        assert cand.solution is not None
        wps = cand.problem.waypoints(cand.solution.w)
        others = [w for k, w in enumerate(wps) if k != j and len(w)]
        if not others:
            return point
        pts = np.vstack([o[:, :3] for o in others])
        nearest = pts[np.argmin(np.linalg.norm(pts - point[:3], axis=1))]
        base = self.task.agents[j].base
        toward = self.home[j][:2] if base is None else np.asarray(base, float)[:2]
        u = np.zeros(4)
        u[:2] = toward - nearest[:2]
        norm = float(np.linalg.norm(u))
        if norm < 1e-9:
            return point
        back = park_point(point, point + self.clearance_m * u / norm, others, self.clearance_m)
        return point if back is None else back

    def _wait_at(self, j: int, wait: WaitPoint | None) -> np.ndarray | None:
        """The point agent ``j`` waits at this cycle: its held point when inside the clearance."""
        if wait is None:
            return None
        if wait.inside and j in self.waiting:
            return self.waiting[j][1].copy()
        return wait.point

    def _tail(self, j: int, qj: np.ndarray, wps: list[np.ndarray]) -> tuple[str, np.ndarray] | None:
        """The point after agent ``j``'s last node: ``(HOME, start)``, ``(PARK, p)`` or none."""
        if self.opts.return_home:
            return HOME, self.home[j]
        if len(wps[j]):
            return None
        others = [w for k, w in enumerate(wps) if k != j and len(w)]
        park = park_point(qj, self.home[j], others, self.clearance_m)
        return None if park is None else (PARK, park)

    def _solve_timing(
        self, obs: Observation, cand: Candidate, rec: CycleRecord
    ) -> tuple[list[AgentRow], TimingSolution]:
        """Lines 11-12: time every agent's row; records the arrivals for the next warm start."""
        waits = self._wait_points(obs, cand)
        self._hold_waits(waits, cand)
        rows = self._agent_rows(obs, cand, waits)

        knots = [row.knots for row in rows]

        def shifted(le_or_eq: tuple[tuple[int, int, int, int], ...]) -> np.ndarray:
            out = [(ja, knots[ja][la], jb, knots[jb][lb]) for ja, la, jb, lb in le_or_eq]
            return np.asarray(out, int).reshape(-1, 4)

        points = [row.points for row in rows]
        self._end_turns(obs, points)
        problem = TimingProblem(
            points=tuple(points),
            v0=self._spline_v0(obs, points),
            stops=tuple(row.stops for row in rows),
            le=shifted(cand.paths.le),
            eq=shifted(cand.paths.eq),
            gap=self.opts.sync_gap,
            accel_weight=self.opts.accel_weight,
            dim_weights=np.array([1.0, 1.0, 1.0, self.opts.theta_scale**2]),
            tau_min=self.opts.tau_min,
            tau_max=self.opts.tau_max,
            tau_init=warm_taus(
                obs.t,
                rows,
                self.arrivals,
                self.opts.accel_weight,
                self.opts.tau_min,
                self.opts.tau_max,
            ),
            v_max=np.asarray(self.opts.v_max, float),
            a_max=np.asarray(self.opts.a_max, float),
        )
        sol = self.timing_solver.solve(problem)
        if not sol.success:
            rec.failures.append("timing")
        self.arrivals = {
            (j, k): obs.t + float(t)
            for j, row in enumerate(rows)
            for k, t in zip(row.keys, np.cumsum(sol.taus[j]), strict=True)
        }
        return rows, sol

    def _end_turns(self, obs: Observation, points: list[np.ndarray]) -> None:
        """End the turn of agents whose velocity across their new direction is <= ``turn_speed``."""
        for j, (_, across) in turn_split(obs.qd, points, self.turning).items():
            if across <= self.opts.turn_speed:
                self.turning.discard(j)

    def _spline_v0(self, obs: Observation, points: list[np.ndarray]) -> tuple[np.ndarray, ...]:
        """Per agent, the initial velocity of its spline [m/s, rad/s].

        The observed velocity ``v``, except for an agent turning: after a backtrack, or after
        a node passed at rest progressed shortly before the agent stopped there, its motion
        was meant for a point that is no longer next. Its spline then starts with only
        ``max(v . u, 0) u``, the part along the direction ``u`` to its next point, so the
        new path is straight and the horizon brakes the rest instead of the spline bending
        around it. The turn ends (:meth:`_end_turns`) once the rest is at most ``turn_speed``.
        """
        qd = np.asarray(obs.qd, float)
        out = [qd[j].copy() for j in range(len(qd))]
        for j, (along, _) in turn_split(qd, points, self.turning).items():
            out[j][:3] = along
        return tuple(out)

    # -- slot 3 ------------------------------------------------------------------------------
    def _limits(self) -> tuple[np.ndarray, np.ndarray]:
        lower = np.array([-np.inf, -np.inf, self.opts.z_min, -np.pi])
        upper = np.array([np.inf, np.inf, np.inf, np.pi])
        return lower, upper

    def _hold_times(self, rows: list[AgentRow], splines: list[HermiteSpline]) -> list[float]:
        """Per agent, the arrival time at its first node still in ``R`` (``inf`` if none).

        The horizon's reference stops there: an agent does not run past a node before the
        node progresses (a pass-through reference would let the horizon cut the corner).
        """
        out = []
        for row, spline in zip(rows, splines, strict=True):
            i = next((i for i, k in enumerate(row.keys) if k == WAIT or k in self.remaining), None)
            out.append(float(spline.knot_times[i + 1]) if i is not None else np.inf)
        return out

    def _solve_horizon(
        self, obs: Observation, splines: list[HermiteSpline], hold: list[float], rec: CycleRecord
    ) -> Command:
        """Lines 24-26: track the splines over ``H`` steps; keep the plan as the next warm start."""
        dt = self.opts.horizon_dt
        ref_pos, ref_vel = horizon_reference(splines, hold, self.opts.horizon_steps, dt)
        lower, upper = self._limits()
        v_max = np.asarray(self.opts.v_max, float)
        qd0 = np.clip(np.asarray(obs.qd, float), -v_max, v_max)
        q0 = np.asarray(obs.q, float)
        steps, min_distance = self.opts.horizon_steps, self.opts.min_distance
        problem = build_horizon_problem(
            q0,
            qd0,
            ref_pos,
            ref_vel,
            dt,
            HorizonLimits(v_max, np.asarray(self.opts.a_max, float), lower, upper, min_distance),
            previous=self.previous_horizon,
            pairs=pairs_in_range(q0, v_max, dt, steps, min_distance),
            w_acc=self.opts.horizon_accel_weight,
        )
        sol = self.horizon_solver.solve(problem)
        if sol.success:
            positions, velocities = sol.positions, sol.velocities
            self.previous_horizon = positions
        else:
            rec.failures.append("horizon")
            positions, velocities = np.clip(ref_pos, lower, upper), ref_vel
            self.previous_horizon = None
        return Command(dt, positions, velocities, self.gripper_closed())

    def gripper_closed(self) -> np.ndarray:
        """Closed exactly for the agents inside a grasp-to-release interval."""
        return progression.grippers_closed(self.task, self.remaining, self.assign)

    def _hold_command(self, obs: Observation) -> Command:
        h, dt = self.opts.horizon_steps, self.opts.horizon_dt
        q = np.repeat(np.asarray(obs.q, float)[None], h, axis=0)
        return Command(dt, q, np.zeros_like(q), self.gripper_closed())

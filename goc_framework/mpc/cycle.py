"""One GoC-MPC cycle (paper Algorithm 1) and the state it carries between cycles.

Per cycle: backtrack on violated cut edges, take the subgraph of the remaining nodes
``R``, solve the waypoints and assignment (slot 1), thread one spline per agent through
its waypoints (slot 2: timing), progress phases whose next crossing is within the cutoff
and whose constraints hold, and track the splines over a short horizon (slot 3).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from goc_framework.errors import ConfigError, choices
from goc_framework.interfaces.planner import CycleOutput, CycleRecord
from goc_framework.interfaces.world import Command, Observation
from goc_framework.model.constraints import Constraint
from goc_framework.model.graph import TaskGraph
from goc_framework.planning.approach import with_approach
from goc_framework.planning.assignment.search import (
    Candidate,
    SearchOptions,
    WaypointContext,
    candidate,
    search,
    solve_candidate,
)
from goc_framework.planning.observed import KeypointMemory, operand_vector
from goc_framework.planning.problems.clearance import first_clear, last_clear
from goc_framework.planning.problems.horizon import build_horizon_problem
from goc_framework.planning.problems.timing import TimingProblem
from goc_framework.planning.problems.waypoint import WaypointOptions, tightened
from goc_framework.planning.slots import HorizonSolver, TimingSolution, TimingSolver, WaypointSolver
from goc_framework.planning.splines import HermiteSpline

SearchHook = Callable[
    [WaypointContext, tuple[int, ...], dict[tuple[int, str], np.ndarray], Candidate | None], None
]
"""``hook(ctx, incumbent, warm, chosen)`` after an assignment search."""

HOME = "<home>"
"""Path key of the final return-home waypoint."""
WAIT = "<wait>"
"""Path key of the wait point before a node that waits for another agent."""
PARK = "<park>"
"""Path key of the park point of an agent without remaining nodes."""
SETTLE_JUMP = 0.02
"""Largest change of an observed grasp offset from one cycle to the next that settling
follows [m]."""
MIN_SEGMENT = 1e-3
"""A wait or park point closer than this to where it would be is left out [m]."""
STILL = (0.01, 0.05)
"""A waypoint within this distance [m] and tilt [rad] of the point before it is a stop: the
agent holds still there (while another acts), and a spline passing it with a velocity would
swing out and back instead."""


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
        if self.assignment not in ASSIGNMENT_STRATEGIES:
            raise ConfigError(
                f"planner.assignment={self.assignment!r}; valid: {choices(ASSIGNMENT_STRATEGIES)}"
            )
        positive = ("cutoff", "horizon_dt", "accel_weight", "tau_min", "tau_max", "plan_tol_scale")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ConfigError(f"planner.{name} must be positive, got {getattr(self, name)}")
        for name in ("turn_speed", "min_distance", "clearance", "horizon_accel_weight"):
            if getattr(self, name) < 0:
                raise ConfigError(f"planner.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("horizon_steps", "reassign_period", "infeasible_patience", "solve_top"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"planner.{name} must be at least 1, got {getattr(self, name)}")
        for name in ("v_max", "a_max"):
            vec = getattr(self, name)
            if len(vec) != 4 or min(vec) <= 0:
                raise ConfigError(f"planner.{name} must be 4 positive numbers, got {list(vec)}")


ASSIGNMENT_STRATEGIES = ("model", "exhaustive")


class GocMpc:
    """The GoC-MPC controller: Algorithm 1 with its state between cycles.

    Args:
        task: The task graph.
        waypoint_solver: Slot 1 backend.
        timing_solver: Slot 2 backend.
        horizon_solver: Slot 3 backend.
        options: Cycle settings.
    """

    def __init__(
        self,
        task: TaskGraph,
        waypoint_solver: WaypointSolver,
        timing_solver: TimingSolver,
        horizon_solver: HorizonSolver,
        options: CycleOptions | None = None,
    ) -> None:
        self.task = task
        self.opts = options or CycleOptions()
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
        self.settling: dict[str, tuple[int, float, np.ndarray]] = {}
        self.last_gripper: dict[int, np.ndarray] = {}
        self.waiting: dict[int, tuple[str, np.ndarray]] = {}
        self.cand: Candidate | None = None
        self.warm: dict[tuple[int, str], np.ndarray] = {}
        self.arrivals: dict[tuple[int, str], float] = {}
        self.turning: set[int] = set()
        self.previous_horizon: np.ndarray | None = None
        self.need_search = True
        self.cycles_since_search = 0
        self.infeasible_cycles = 0
        self.searched_once = False
        self.status = "running"
        self.reason = ""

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
        """Run one cycle on an observation and return the command and its record."""
        t_start = time.perf_counter()
        obs = self._predict_held(self.memory.complete(obs))
        self._settle_offsets(obs)
        rec = CycleRecord(t=obs.t, times={}, assign=self.assign, remaining=())
        self._backtrack(obs, rec)
        if not self.remaining:
            self.status, rec.remaining = "done", ()
            return CycleOutput(self._hold_command(obs), rec)
        t0 = time.perf_counter()
        cand = self._waypoints(obs, rec)
        rec.times["waypoint"] = time.perf_counter() - t0
        if cand is None:
            rec.times["total"] = time.perf_counter() - t_start
            rec.remaining = self.ordered_remaining
            return CycleOutput(self._hold_command(obs), rec)
        t0 = time.perf_counter()
        keys, points, timing = self._timing(obs, cand, rec)
        rec.times["timing"] = time.perf_counter() - t0
        splines = [
            HermiteSpline(p, v, tau)
            for p, v, tau in zip(points, timing.velocities, timing.taus, strict=True)
        ]
        stopped = self._progress(obs, cand, keys, timing, rec)
        if not self.remaining:
            self.status = "done"
        hold = self._hold_times(keys, splines)
        for j in stopped:
            splines[j], hold[j] = _at_rest(obs.q[j]), np.inf
        for j, (_, point) in self.waiting.items():
            if j not in stopped:  # held where it began to wait (see _wait_point)
                splines[j], hold[j] = _at_rest(point), np.inf
        t0 = time.perf_counter()
        command = self._horizon(obs, splines, hold, rec)
        rec.times["horizon"] = time.perf_counter() - t0
        rec.times["total"] = time.perf_counter() - t_start
        rec.assign, rec.remaining = self.assign, self.ordered_remaining
        return CycleOutput(command, rec)

    # -- backtracking and progression -------------------------------------------------------
    def _stale(self, c: Constraint, obs: Observation) -> bool:
        """Whether ``c`` reads a keypoint older than ``max_keypoint_age``."""
        limit = self.opts.max_keypoint_age
        if limit == float("inf"):
            return False  # the default: no keypoint is ever too old (skip the operand walk)
        return any(
            op.kind == "keypoint" and obs.keypoint_age.get(op.ref, 0.0) > limit for op in c.operands
        )

    def _violation(self, c: Constraint, actors: tuple[int, ...], obs: Observation) -> float:
        return c.violation(operand_vector(c, actors, obs, self.offsets))

    def _backtrack(self, obs: Observation, rec: CycleRecord) -> None:
        """Lines 1-6: a violated cut-edge constraint returns its source node to ``R``."""
        changed = True
        while changed:
            changed = False
            for e in self.task.cut_edges(self.remaining):
                actors = self.task.actors_of(self.task.nodes[e.source], self.assign)
                for c in e.constraints:
                    if self._stale(c, obs):
                        continue
                    viol = self._violation(c, actors, obs)
                    if viol >= self.opts.backtrack_epsilon:
                        self.remaining.add(e.source)
                        self.need_search = True
                        self.turning.update(actors)
                        rec.events.append(
                            {
                                "type": "backtrack",
                                "node": e.source,
                                "edge": f"{e.source}->{e.target}",
                                "agents": list(actors),
                                "violation": viol,
                                "t": obs.t,
                            }
                        )
                        changed = True
                        break
                if changed:
                    break

    def _node_holds(self, node_id: str, obs: Observation) -> bool:
        node = self.task.nodes[node_id]
        actors = self.task.actors_of(node, self.assign)
        return all(
            not self._stale(c, obs) and self._violation(c, actors, obs) <= self.opts.epsilon
            for c in node.constraints
        )

    def _progress(
        self,
        obs: Observation,
        cand: Candidate,
        keys: list[list[str]],
        timing: TimingSolution,
        rec: CycleRecord,
    ) -> set[int]:
        """Lines 13-20: progress a next node whose crossing is within the cutoff and holds.

        Every agent acting at the node must have it next and reach it within ``cutoff``,
        and the node must have no remaining predecessor.

        Returns:
            The agents that just progressed a node passed at rest: they stop where they are
            (their splines were about to stop them at its waypoint, which they need no
            longer reach) and turn towards their next point (:meth:`_spline_v0`).
        """
        stopped: set[int] = set()
        for v in dict.fromkeys(p[0] for p in cand.paths.paths if p):  # agent order: reproducible
            acting = cand.actors[v]
            if any(keys[j][0] != v or timing.taus[j][0] > self.opts.cutoff for j in acting):
                continue
            if any(u in self.remaining for u in self.preds[v]) or not self._node_holds(v, obs):
                continue
            self.remaining.discard(v)
            self.need_search = True
            if self._passed_at_rest(v, cand):
                stopped.update(acting)
            if self.task.nodes[v].gripper is not None:
                self.last_gripper.update({j: np.asarray(obs.q[j], float).copy() for j in acting})
            self._record_grasp(v, obs)
            rec.events.append({"type": "progress", "node": v, "agents": list(acting), "t": obs.t})
        self.turning |= stopped
        return stopped

    def _record_grasp(self, v: str, obs: Observation) -> None:
        """Remember ``r_k = p_k - q_p`` for the keypoints carried out of a completed grasp."""
        for e in self.task.edges:
            if e.source == v and e.held_keypoints:
                holder = self.task.holder(e, self.assign)
                for k in e.held_keypoints:
                    self.offsets[k] = np.asarray(obs.keypoints[k], float) - obs.q[holder][:3]
                    self.settling[k] = (holder, obs.t + self.opts.grasp_settle, self.offsets[k])

    def _predict_held(self, obs: Observation) -> Observation:
        """Held keypoints not observed this cycle move with their gripper.

        :meth:`~goc_framework.planning.observed.KeypointMemory.carry` with the holders of the hold
        edges out of completed nodes.
        """
        if self.memory.fresh >= obs.keypoints.keys():
            return obs
        held = {
            k: self.task.holder(e, self.assign)
            for e in self.task.cut_edges(self.remaining)
            for k in e.held_keypoints
        }
        return self.memory.carry(obs, held, self.offsets)

    def _settle_offsets(self, obs: Observation) -> None:
        """Let ``r_k`` follow the observed object while it moves with its gripper after a grasp.

        A closing gripper centres the object between its fingers and a held object may slip,
        so the offset recorded at the grasp drifts from the true one; during the settling
        time the offset is the observed one as long as it changes by at most
        :data:`SETTLE_JUMP` from one cycle to the next. A larger jump (the object knocked
        out) ends the settling, and backtracking takes over.
        """
        for k, (holder, until, last) in list(self.settling.items()):
            if obs.t > until or k not in self.offsets or k not in obs.keypoints:
                del self.settling[k]
                continue
            new = np.asarray(obs.keypoints[k], float) - np.asarray(obs.q[holder][:3], float)
            if float(np.linalg.norm(new - last)) > SETTLE_JUMP:
                del self.settling[k]
                continue
            self.offsets[k] = new
            self.settling[k] = (holder, until, new)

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

    def _waypoints(self, obs: Observation, rec: CycleRecord) -> Candidate | None:
        ctx = self._context(obs)
        self.cycles_since_search += 1
        if self.need_search or self.cycles_since_search >= self.opts.reassign_period:
            best, rec.solves = search(
                ctx, self.waypoint_solver, self.assign, self.warm, self.search_options
            )
            self.need_search, self.cycles_since_search = False, 0
            if self.on_search is not None:
                self.on_search(ctx, self.assign, self.warm, best)
        else:
            best = self._reuse(ctx) or candidate(ctx, self.assign)
            if best is not None:
                solve_candidate(best, self.waypoint_solver, self.warm)
                rec.solves = 1
                best = best if np.isfinite(best.cost) else None
        if best is None:
            return self._waypoint_failure(ctx, obs, rec)
        self.infeasible_cycles = 0
        if best.assign != self.assign and self.searched_once:
            rec.events.append(
                {"type": "reassign", "from": list(self.assign), "to": list(best.assign), "t": obs.t}
            )
        self.searched_once = True
        self.assign, self.cand = best.assign, best
        self.warm = {
            key: best.problem.waypoint(best.solution.w, *key).copy() for key in best.problem.index
        }  # type: ignore[union-attr]
        return best

    def _reuse(self, ctx: WaypointContext) -> Candidate | None:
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
            rec.events.append({"type": "infeasible", "reason": self.reason, "t": obs.t})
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
        self, obs: Observation, cand: Candidate
    ) -> tuple[list[list[str]], list[np.ndarray], list[np.ndarray], list[list[int]]]:
        """Per agent: path keys, spline points ``(N_j + 1, 4)`` (row 0 = ``q0``), stops, knots.

        A node whose waypoint is where the agent already is (:data:`STILL`) is passed at
        rest. An agent whose next node waits for another agent's node (an ``E<=`` row into it)
        first goes to a wait point on its straight approach (:meth:`_wait_point`) and holds
        there. After its last node an agent returns home (``return_home``) or parks
        (:meth:`_park_point`). With ``approach_height > 0`` grasp and release waypoints are
        approached and left vertically (:func:`~goc_framework.planning.approach.with_approach`). The
        last list gives, per agent, the spline knot (0 = first point after ``q0``) of each
        node of its path, so the ``E<=``/``E=`` rows keep their meaning.
        """
        assert cand.solution is not None
        wps = cand.problem.waypoints(cand.solution.w)
        q = np.asarray(obs.q, float)
        keys, points, stops, knots = [], [], [], []
        for j, path in enumerate(cand.paths.paths):
            rows = [q[j], *wps[j]]
            stop = [
                self._passed_at_rest(v, cand) or _still(rows[i], rows[i + 1])
                for i, v in enumerate(path)
            ]
            key = list(path)
            wait = self._wait_point(j, q[j], wps, cand.paths.le, path[0] if path else "")
            if wait is not None:
                rows.insert(1, wait)
                stop.insert(0, True)
                key.insert(0, WAIT)
            tail = self._tail_point(j, q[j], wps)
            if tail is not None:
                rows.append(tail[1])
                stop.append(True)
                key.append(tail[0])
            grip = [k in self.task.nodes and self.task.nodes[k].gripper is not None for k in key]
            spline = with_approach(
                key,
                np.asarray(rows, float).reshape(-1, 4),
                stop,
                grip,
                self.opts.approach_height,
                self.last_gripper.get(j),
            )
            first = 1 + int(wait is not None)
            knots.append([spline.index[first + i] - 1 for i in range(len(path))])
            points.append(spline.points)
            stops.append(np.asarray(spline.stops, bool))
            keys.append(spline.keys)
        return keys, points, stops, knots

    def _passed_at_rest(self, v: str, cand: Candidate) -> bool:
        """Whether node ``v`` is a stop: it acts with the gripper or several agents meet there."""
        return self.task.nodes[v].gripper is not None or len(cand.actors[v]) > 1

    def _wait_point(
        self,
        j: int,
        qj: np.ndarray,
        wps: list[np.ndarray],
        le: tuple[tuple[int, int, int, int], ...],
        node_id: str,
    ) -> np.ndarray | None:
        """Where agent ``j`` waits before its first node, or ``None`` (it waits at the node).

        With ``W`` its first waypoint and ``b_i`` the waypoints of the ``E<=`` rows into it,
        the wait point is the last point of the segment ``q_j -> W`` outside every ball
        ``|p - b_i| < c`` with ``c`` = :attr:`clearance_m`
        (:func:`~goc_framework.planning.problems.clearance.last_clear`), with the tilt interpolated
        along the segment. It is on the straight approach, so waiting there costs no path
        length; when no ball meets the segment there is none. An agent already inside a
        ball waits where it was when it began to wait for ``node_id`` (remembered in
        :attr:`waiting`), not wherever it is now, and the horizon holds it exactly there: a
        wait point that moved with the agent, or a slow spline back to it, would not hold
        it against a world's drift (an arm sagging under its load would sink on).
        """
        blockers = [wps[ja][la][:3] for ja, la, jb, lb in le if jb == j and lb == 0]
        if not blockers:
            self.waiting.pop(j, None)
            return None
        node = wps[j][0]
        wait = last_clear(node[:3], qj[:3], np.asarray(blockers), self.clearance_m)
        span = float(np.linalg.norm(qj[:3] - node[:3]))
        frac = float(np.linalg.norm(wait - node[:3])) / span if span > 0.0 else 0.0
        if frac * span <= MIN_SEGMENT:
            self.waiting.pop(j, None)
            return None
        point = np.array([*wait, node[3] + frac * (qj[3] - node[3])])
        if frac < 1.0:  # outside every ball: waits on its approach
            self.waiting.pop(j, None)
            return point
        held = self.waiting.get(j)
        if held is None or held[0] != node_id:
            held = self.waiting[j] = (node_id, point)
        return held[1].copy()

    def _tail_point(
        self, j: int, qj: np.ndarray, wps: list[np.ndarray]
    ) -> tuple[str, np.ndarray] | None:
        """The point after agent ``j``'s last node: ``(HOME, start)``, ``(PARK, p)`` or none."""
        if self.opts.return_home:
            return HOME, self.home[j]
        if len(wps[j]):
            return None
        park = self._park_point(j, qj, wps)
        return None if park is None else (PARK, park)

    def _park_point(self, j: int, qj: np.ndarray, wps: list[np.ndarray]) -> np.ndarray | None:
        """Where an agent without remaining nodes goes, or ``None`` (it stays put).

        The first point of the segment from ``q_j`` to its start that is at least
        :attr:`clearance_m` from every remaining waypoint of the other agents
        (:func:`~goc_framework.planning.problems.clearance.first_clear`): the shortest retreat
        along that segment, none when ``q_j`` is already clear.
        """
        others = [w[:, :3] for k, w in enumerate(wps) if k != j and len(w)]
        if not others:
            return None
        home = self.home[j]
        park = first_clear(qj[:3], home[:3], np.vstack(others), self.clearance_m)
        if float(np.linalg.norm(park - qj[:3])) <= MIN_SEGMENT:
            return None
        return np.array([*park, qj[3]])

    def _timing(
        self, obs: Observation, cand: Candidate, rec: CycleRecord
    ) -> tuple[list[list[str]], list[np.ndarray], TimingSolution]:
        keys, points, stops, knots = self._agent_rows(obs, cand)

        def shifted(rows: tuple[tuple[int, int, int, int], ...]) -> np.ndarray:
            out = [(ja, knots[ja][la], jb, knots[jb][lb]) for ja, la, jb, lb in rows]
            return np.asarray(out, int).reshape(-1, 4)

        problem = TimingProblem(
            points=tuple(points),
            v0=self._spline_v0(obs, points),
            stops=tuple(stops),
            le=shifted(cand.paths.le),
            eq=shifted(cand.paths.eq),
            gap=self.opts.sync_gap,
            accel_weight=self.opts.accel_weight,
            dim_weights=np.array([1.0, 1.0, 1.0, self.opts.theta_scale**2]),
            tau_min=self.opts.tau_min,
            tau_max=self.opts.tau_max,
            tau_init=self._tau_init(obs.t, keys, points),
            v_max=np.asarray(self.opts.v_max, float),
            a_max=np.asarray(self.opts.a_max, float),
        )
        sol = self.timing_solver.solve(problem)
        if not sol.success:
            rec.failures.append("timing")
        self.arrivals = {
            (j, k): obs.t + float(t)
            for j, key in enumerate(keys)
            for k, t in zip(key, np.cumsum(sol.taus[j]), strict=True)
        }
        return keys, points, sol

    def _spline_v0(self, obs: Observation, points: list[np.ndarray]) -> tuple[np.ndarray, ...]:
        """Per agent, the initial velocity of its spline [m/s, rad/s].

        The observed velocity ``v``, except for an agent turning: after a backtrack, or after
        a node passed at rest progressed shortly before the agent stopped there, its motion
        was meant for a point that is no longer next. Its spline then starts with only
        ``max(v . u, 0) u``, the part along the direction ``u`` to its next point, so the
        new path is straight and the horizon brakes the rest instead of the spline bending
        around it. The turn ends once the rest is at most ``turn_speed``.
        """
        qd = np.asarray(obs.qd, float)
        out = [qd[j].copy() for j in range(len(qd))]
        for j in sorted(self.turning):
            ahead = points[j][1, :3] - points[j][0, :3] if len(points[j]) > 1 else np.zeros(3)
            norm = float(np.linalg.norm(ahead))
            u = ahead / norm if norm > MIN_SEGMENT else np.zeros(3)
            along = max(float(qd[j, :3] @ u), 0.0) * u
            if float(np.linalg.norm(qd[j, :3] - along)) <= self.opts.turn_speed:
                self.turning.discard(j)
            else:
                out[j][:3] = along
        return tuple(out)

    def _tau_init(
        self, t: float, keys: list[list[str]], points: list[np.ndarray]
    ) -> tuple[np.ndarray, ...]:
        """Warm start: previous arrival times as time deltas from ``t`` where known.

        A segment into a waypoint without a previous arrival gets the rest-to-rest optimum
        ``(36 w L^2)^(1/4)`` of its length ``L``.
        """
        out = []
        w = self.opts.accel_weight
        for j, key in enumerate(keys):
            lengths = np.linalg.norm(np.diff(points[j][:, :3], axis=0), axis=1)
            rest = (36.0 * w * lengths**2) ** 0.25
            taus, prev = [], 0.0
            for i, k in enumerate(key):
                arrival = self.arrivals.get((j, k))
                if arrival is not None and arrival - t > prev:
                    taus.append(arrival - t - prev)
                else:
                    taus.append(rest[i])
                prev += taus[-1]
            out.append(np.clip(np.asarray(taus, float), self.opts.tau_min, self.opts.tau_max))
        return tuple(out)

    # -- slot 3 ------------------------------------------------------------------------------
    def _limits(self) -> tuple[np.ndarray, np.ndarray]:
        lower = np.array([-np.inf, -np.inf, self.opts.z_min, -np.pi])
        upper = np.array([np.inf, np.inf, np.inf, np.pi])
        return lower, upper

    def _hold_times(self, keys: list[list[str]], splines: list[HermiteSpline]) -> list[float]:
        """Per agent, the arrival time at its first node still in ``R`` (``inf`` if none).

        The horizon's reference stops there: an agent does not run past a node before the
        node progresses (a pass-through reference would let the horizon cut the corner).
        """
        out = []
        for key, spline in zip(keys, splines, strict=True):
            i = next((i for i, k in enumerate(key) if k == WAIT or k in self.remaining), None)
            out.append(float(spline.knot_times[i + 1]) if i is not None else np.inf)
        return out

    def _horizon(
        self, obs: Observation, splines: list[HermiteSpline], hold: list[float], rec: CycleRecord
    ) -> Command:
        h, dt = self.opts.horizon_steps, self.opts.horizon_dt
        ts = dt * np.arange(1, h + 1)
        samples = [_held(s, ts, t_hold) for s, t_hold in zip(splines, hold, strict=True)]
        ref_pos = np.stack([p for p, _ in samples], axis=1)
        ref_vel = np.stack([v for _, v in samples], axis=1)
        lower, upper = self._limits()
        v_max = np.asarray(self.opts.v_max, float)
        qd0 = np.clip(np.asarray(obs.qd, float), -v_max, v_max)
        problem = build_horizon_problem(
            np.asarray(obs.q, float),
            qd0,
            ref_pos,
            ref_vel,
            dt,
            v_max,
            np.asarray(self.opts.a_max, float),
            lower,
            upper,
            self.opts.min_distance,
            previous=self.previous_horizon,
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
        closed = np.zeros(self.task.num_agents, dtype=bool)
        for e in self.task.cut_edges(self.remaining):
            if e.held_keypoints:
                closed[self.task.holder(e, self.assign)] = True
        return closed

    def _hold_command(self, obs: Observation) -> Command:
        h, dt = self.opts.horizon_steps, self.opts.horizon_dt
        q = np.repeat(np.asarray(obs.q, float)[None], h, axis=0)
        return Command(dt, q, np.zeros_like(q), self.gripper_closed())


def _at_rest(q: np.ndarray) -> HermiteSpline:
    """The constant spline at ``q`` (a reference that stops an agent where it is)."""
    point = np.asarray(q, float).reshape(1, -1)
    return HermiteSpline(point, np.zeros_like(point), np.zeros(0))


def _held(spline: HermiteSpline, ts: np.ndarray, t_hold: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample ``spline`` at ``ts`` [s], frozen (zero velocity) from ``t_hold`` on."""
    pos, vel = spline.evaluate(np.minimum(ts, t_hold))
    vel[ts >= t_hold] = 0.0
    return pos, vel


def _still(before: np.ndarray, after: np.ndarray) -> bool:
    """Whether ``after`` is within :data:`STILL` of ``before`` (position and tilt)."""
    d = np.asarray(after, float) - np.asarray(before, float)
    return bool(np.linalg.norm(d[:3]) < STILL[0] and abs(d[3]) < STILL[1])

"""``planner=rekep``: a ReKep-style baseline (one sequence of stages, static assignment).

The graph is linearised once, at reset, into a sequence of stages under a static assignment
(:mod:`goc_rekep.stages`). Only the agents of the current stage act; the others hold still.
Every ``replan_every`` control steps, from the current observation:

1. *Backtracking*: when a path constraint of the current stage (an edge constraint spanning
   it, e.g. ``hold``) is violated by more than ``backtrack_threshold``, the sequence goes back
   to the stage of that edge's source (the grasp) and every stage from there is redone.
2. *Subgoal*: the acting agents' configuration satisfying the stage's node constraints
   (:mod:`goc_rekep.subgoal`).
3. *Path*: intermediate waypoints to the subgoal, minimising length and roughness subject to
   the stage's path constraints (:mod:`goc_rekep.path`).

Both solves run dual annealing on the first iteration of a stage and warm-started SLSQP on
later ones (:mod:`goc_rekep.optimize`). Between re-plans the path is followed at a
trapezoidal speed profile. As in ReKep's ``main.py``, a stage ends with its final move: once
every point of the path has been sent, re-planning stops, and the stage is complete when its
agents are within 3 cm and 3 degrees of the subgoal, or after 2.67 s (ReKep's 40 control
steps); its subgoal constraints are not checked on the observation. A grasp stage is complete
when its agents are at the subgoal and at rest and its node constraints hold on the observed
state (``completion`` sets this for every stage). Then the node's gripper command is sent (a
grasp closes, a release opens) and the next stage starts. Entering a grasp stage opens its
gripper.

Grasping is where this departs from ReKep, in ReKep's favour: ReKep stops 5 cm short of the
grasp pose (within 3 cm) and then pushes 10 cm on along the approach axis before closing,
so its fingers close wherever that push ends, up to 3 cm off sideways; here the column
descent ends at the grasp subgoal itself.

Records use goc-framework's slot names so its metrics apply unchanged: ``waypoint`` is the
subgoal solve, ``timing`` the path solve, ``horizon`` building the command.
"""

from __future__ import annotations

import dataclasses
import inspect
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from goc_framework.interfaces.events import Backtrack, Infeasible, Progress
from goc_framework.interfaces.options import check_options
from goc_framework.interfaces.planner import (
    SYSTEM_CLOCKS,
    Clocks,
    CycleOutput,
    CycleRecord,
    Planner,
    safer,
    stamp,
)
from goc_framework.interfaces.world import Command, Observation
from goc_framework.model.constraints import Hold
from goc_framework.model.graph import TaskGraph
from goc_framework.planning.approach import LIFT_RADIUS, in_column, lift_point
from goc_framework.planning.observed import KeypointMemory, operand_vector
from goc_framework.planning.problems.clearance import first_clear
from goc_framework.planning.problems.waypoint import WaypointOptions, tightened
from goc_framework.planning.slots import HorizonSolver, TimingSolver, WaypointSolver
from goc_rekep import path as paths
from goc_rekep import subgoal as subgoals
from goc_rekep.optimize import SolveOptions, solve
from goc_rekep.stages import Stage, linearise, static_assignment

SOLVER_SLOTS = ("waypoint_solver", "timing_solver", "horizon_solver")
CODE_ONLY = (*SOLVER_SLOTS, "clocks")
"""Constructor arguments that are not configuration keys (:meth:`RekepPlanner.default_config`)."""
COMPLETIONS = ("reached", "observed")
"""Values of ``planner.completion``: ReKep's stage completion, or GoC-MPC's node check."""
NUMERICAL_SLACK = 1e-9
"""A node's constraints hold when violated by at most this (a subgoal on a bound is reached
up to rounding)."""
"""Keywords ``goc run`` passes to every planner; this one ignores them."""


@dataclass(frozen=True)
class RekepOptions:
    """Settings of the baseline (see :class:`RekepPlanner` for their meaning).

    Checked on construction: counts are integers >= 1, ``seed`` an integer >= 0,
    ``finite_differences`` ``true`` or ``false``, ``completion`` one of
    :data:`COMPLETIONS`, the limits 4 positive finite numbers, and every other option a
    finite number (> 0 or >= 0, as :meth:`_check` lists).

    Raises:
        ConfigError: Naming ``planner.NAME``, what it takes and the value.
    """

    replan_every: int
    horizon_steps: int
    horizon_dt: float
    v_max: tuple[float, ...]
    a_max: tuple[float, ...]
    path_points: int
    smooth_weight: float
    anneal_maxiter: int
    anneal_maxfun: int
    local_maxiter: int
    penalty: float
    feas_tol: float
    subgoal_tol: float
    settle_speed: float
    completion: str
    reach_tol: float
    reach_tol_theta: float
    reach_timeout: float
    backtrack_threshold: float
    patience: int
    finite_differences: bool
    plan_tol_scale: float
    theta_scale: float
    z_min: float
    clearance: float
    approach_height: float
    seed: int

    def __post_init__(self) -> None:
        self._check()
        for f in dataclasses.fields(self):  # checked: an int given for a float is a float
            if f.type == "float":
                object.__setattr__(self, f.name, float(getattr(self, f.name)))

    def _check(self) -> None:
        """Check every option's type and range (:func:`check_options`)."""
        check_options(
            self,
            counts=(
                "replan_every",
                "horizon_steps",
                "path_points",
                "anneal_maxiter",
                "anneal_maxfun",
                "local_maxiter",
                "patience",
            ),
            positive=(
                "horizon_dt",
                "penalty",
                "feas_tol",
                "subgoal_tol",
                "settle_speed",
                "reach_tol",
                "reach_tol_theta",
                "reach_timeout",
                "backtrack_threshold",
                "plan_tol_scale",
                "theta_scale",
            ),
            one_of={"completion": COMPLETIONS},
            nonnegative=("smooth_weight", "clearance", "approach_height", "seed"),
            finite=("z_min",),
            vectors={"v_max": 4, "a_max": 4},
        )


class RekepPlanner(Planner):
    """ReKep-style baseline: one sequence of stages, static assignment, backtracking.

    Args:
        waypoint_solver: Ignored (accepted because ``goc run`` passes every slot backend).
        timing_solver: Ignored.
        horizon_solver: Ignored.
        replan_every: Re-plan (subgoal and path) every this many control steps.
        horizon_steps: ``H``, samples of the command.
        horizon_dt: ``dt`` of the command samples [s].
        v_max: Velocity limits ``(x, y, z, theta)`` the command respects [m/s, rad/s].
        a_max: Accelerations of the speed profile ``(x, y, z, theta)`` [m/s^2, rad/s^2].
        path_points: ``N``, intermediate control points of the path.
        smooth_weight: ``w_s``, weight of the path's smoothness term [1/m].
        anneal_maxiter: Global-search iterations of dual annealing (first iteration of a
            stage).
        anneal_maxfun: Soft limit on the objective calls of one dual annealing run.
        local_maxiter: Iteration limit of every SLSQP run.
        penalty: Penalty weight of violated constraints in the global search.
        feas_tol: Max violation of an accepted subgoal or path.
        subgoal_tol: The agents are at the subgoal when every coordinate is within this [m]
            (tilt within ``subgoal_tol / theta_scale`` [rad]).
        settle_speed: ... and their speed is at most this [m/s].
        completion: When a stage without a grasp is complete. ``"reached"`` (ReKep's
            ``main.py``): once every point of its path has been sent (:attr:`Trajectory.sent`),
            the stage's agents stop re-planning and the stage is complete when every one is
            within ``reach_tol`` of its subgoal (tilt within ``reach_tol_theta``), or when
            ``reach_timeout`` has passed; its node constraints are not checked. ``"observed"``:
            as a grasp stage, when the agents are at the subgoal (``subgoal_tol``), at rest
            (``settle_speed``) and the node constraints hold on the observed state (GoC-MPC's
            own node completion). A grasp stage always uses ``"observed"``.
        reach_tol: Distance to the subgoal of a reached final move [m] (ReKep: 0.03).
        reach_tol_theta: Tilt error of a reached final move [rad] (ReKep: 3 degrees).
        reach_timeout: A final move not reached by then ends anyway [s] (ReKep: 40 control
            steps at 15 Hz).
        backtrack_threshold: A path constraint violated by more than this (in its own units)
            sends the sequence back to the stage of its edge's source (ReKep: 0.10).
        patience: Give up after this many failed subgoal solves in a row.
        finite_differences: Differentiate the subgoal and path problems by finite
            differences, as ReKep does with its black-box constraint functions (``False``:
            use the constraints' analytic Jacobians).
        plan_tol_scale: Subgoals are planned with the tolerances scaled by this.
        theta_scale: Metres per radian of tilt in the subgoal and path objectives [m/rad].
        z_min: Lowest gripper height [m].
        clearance: Gripper clearance [m], as GoC-MPC's ``clearance``: before a stage's
            agents move, every other agent closer than this to their subgoal backs off
            towards its start until it is this far (GoC-MPC's park rule); 0: never.
        approach_height: ``h`` [m], as GoC-MPC's ``approach_height``: a grasp or release
            subgoal ``W`` is approached through ``W + (0, 0, h)``, and an agent that has just
            grasped or released goes straight up by ``h`` before it moves on or retreats;
            0: never (a world with physical arms raises it, :meth:`adopt_margins`).
        seed: Seed of the global search.
        clocks: The clocks the steps are measured with (a Python argument, not a
            configuration key; default: the system clocks,
            :data:`~goc_framework.interfaces.planner.SYSTEM_CLOCKS`).

    Raises:
        ConfigError: An option is out of range.
    """

    name = "rekep"

    def __init__(
        self,
        waypoint_solver: WaypointSolver | None = None,
        timing_solver: TimingSolver | None = None,
        horizon_solver: HorizonSolver | None = None,
        replan_every: int = 5,
        horizon_steps: int = 10,
        horizon_dt: float = 0.05,
        v_max: Sequence[float] = (0.5, 0.5, 0.5, 1.5),
        a_max: Sequence[float] = (2.5, 2.5, 2.5, 8.0),
        path_points: int = 4,
        smooth_weight: float = 1.0,
        anneal_maxiter: int = 50,
        anneal_maxfun: int = 3000,
        local_maxiter: int = 100,
        penalty: float = 1e4,
        feas_tol: float = 1e-3,
        subgoal_tol: float = 0.01,
        settle_speed: float = 0.02,
        completion: str = "reached",
        reach_tol: float = 0.03,
        reach_tol_theta: float = 0.0524,
        reach_timeout: float = 2.67,
        backtrack_threshold: float = 0.10,
        patience: int = 40,
        finite_differences: bool = True,
        plan_tol_scale: float = 0.5,
        theta_scale: float = 0.1,
        z_min: float = 0.0,
        clearance: float = 0.08,
        approach_height: float = 0.0,
        seed: int = 0,
        clocks: Clocks | None = None,
    ) -> None:
        self.options = RekepOptions(
            replan_every=replan_every,
            horizon_steps=horizon_steps,
            horizon_dt=horizon_dt,
            v_max=_limits(v_max),
            a_max=_limits(a_max),
            path_points=path_points,
            smooth_weight=smooth_weight,
            anneal_maxiter=anneal_maxiter,
            anneal_maxfun=anneal_maxfun,
            local_maxiter=local_maxiter,
            penalty=penalty,
            feas_tol=feas_tol,
            subgoal_tol=subgoal_tol,
            settle_speed=settle_speed,
            completion=completion,
            reach_tol=reach_tol,
            reach_tol_theta=reach_tol_theta,
            reach_timeout=reach_timeout,
            backtrack_threshold=backtrack_threshold,
            patience=patience,
            finite_differences=finite_differences,
            plan_tol_scale=plan_tol_scale,
            theta_scale=theta_scale,
            z_min=z_min,
            clearance=clearance,
            approach_height=approach_height,
            seed=seed,
        )
        self.clocks = SYSTEM_CLOCKS if clocks is None else clocks
        opts = self.options
        self.solve_options = SolveOptions(
            anneal_maxiter=opts.anneal_maxiter,
            anneal_maxfun=opts.anneal_maxfun,
            local_maxiter=opts.local_maxiter,
            penalty=opts.penalty,
            feas_tol=opts.feas_tol,
            finite_differences=opts.finite_differences,
        )
        self.wp_options = WaypointOptions(theta_scale=opts.theta_scale, z_min=opts.z_min)
        self.entered: dict[int, np.ndarray] = {}
        """Agent -> the grasp or release subgoal whose column it entered in this stage."""
        self.v_max = np.asarray(opts.v_max, float)
        self.speed = float(self.v_max[:3].min())
        self.accel = float(min(opts.a_max[:3]))
        self.metric = np.array([1.0, 1.0, 1.0, self.speed / self.v_max[3]])
        """Arc-length metric of the speed profile: every axis within its limit."""
        self.scale = np.array([1.0, 1.0, 1.0, opts.theta_scale])
        self.stages: list[Stage] = []

    def adopt_margins(self, margins: Mapping[str, float]) -> None:
        """Adopt a world's margins as GoC-MPC does.

        ``clearance`` is raised to the world's ``clearance`` or ``min_distance``;
        ``approach_height`` and ``plan_tol_scale`` move to the world's values when those
        are safer (:func:`goc_framework.interfaces.planner.safer`).
        """
        moved: dict[str, Any] = {}  # option name -> its new float (dataclasses.replace)
        wanted = max(float(margins.get(k, 0.0)) for k in ("clearance", "min_distance"))
        if wanted > self.options.clearance:
            moved["clearance"] = wanted
        for key in ("approach_height", "plan_tol_scale"):
            if key in margins and safer(key, float(margins[key]), getattr(self.options, key)):
                moved[key] = float(margins[key])
        if moved:
            self.options = dataclasses.replace(self.options, **moved)

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        """The Hydra node defaults: every keyword of the constructor but :data:`CODE_ONLY`."""
        out: dict[str, Any] = {}
        for p in inspect.signature(cls.__init__).parameters.values():
            if p.name in CODE_ONLY or p.default is p.empty:
                continue
            out[p.name] = list(p.default) if isinstance(p.default, tuple) else p.default
        return out

    # -- state ------------------------------------------------------------------------------
    def reset(self, task: TaskGraph, obs: Observation) -> None:
        """Decide the static assignment, linearise ``task`` and start at its first stage.

        Raises:
            GocError: No static assignment lets every agent hold one object at a time, or
                the observation lacks a keypoint.
        """
        self.task = task
        self.plan_task = tightened(task, self.options.plan_tol_scale)
        self.memory = KeypointMemory(task)
        obs = self.memory.complete(obs)
        q0 = np.asarray(obs.q, float)
        self.assign = static_assignment(task, q0, obs.keypoints)
        self.home = q0.copy()
        self.retreat: paths.Trajectory | None = None
        self.stages = linearise(task, self.assign)
        self.rank = {s.node: s.index for s in self.stages}
        self.closed = np.zeros(task.num_agents, dtype=bool)
        self.offsets: dict[str, np.ndarray] = {}
        self.held: dict[str, int] = {}
        self.last_gripper: dict[int, np.ndarray] = {}
        self.rng = np.random.default_rng(self.options.seed)
        self.idx = 0
        self.steps_since_plan = 0
        self.status, self.reason = "running", ""
        self._enter_stage()

    @property
    def remaining(self) -> tuple[str, ...]:
        """The nodes of the current and later stages."""
        return tuple(s.node for s in self.stages[self.idx :])

    @property
    def stage(self) -> Stage:
        """The current stage."""
        return self.stages[self.idx]

    def _enter_stage(self) -> None:
        """Start the current stage from scratch; a grasp stage opens its gripper first."""
        self.first_iter = True
        self.need_plan = True
        self.subgoal: np.ndarray | None = None
        self.subgoal_x: np.ndarray | None = None
        self.traj: paths.Trajectory | None = None
        self.entered = {}
        self.final_t: float | None = None
        self.fails = 0
        if self.idx >= len(self.stages):
            return
        for c in self.task.nodes[self.stage.node].constraints:
            if c.gripper == "close":
                self._open(self.stage.agents[getattr(c, "actor_index", 0)])

    def _open(self, j: int) -> None:
        self.closed[j] = False
        for k in [k for k, h in self.held.items() if h == j]:
            del self.held[k]

    # -- one control step -------------------------------------------------------------------
    def step(self, obs: Observation) -> CycleOutput:
        """Progress, backtrack and re-plan when due, and follow the current path.

        The record holds the wall and CPU time (:meth:`CycleRecord.stop`) of each stage and
        of the whole step.
        """
        clocks = self.clocks
        start = stamp(clocks)
        # ReKep's rigid attachment of grasped keypoints (its subgoal and path problems
        # already move them so): without it the progress and backtrack checks read the
        # estimate a camera had before the hand covered the cube, and it looked left behind
        obs = self.memory.carry(self.memory.complete(obs), self.held, self.offsets)
        rec = CycleRecord(t=obs.t, times={}, assign=self.assign, remaining=self.remaining)
        if self.status == "running":
            self._start_final_move(obs)
            self._progress(obs, rec)
            self._end_retreat(obs)
            if self.idx >= len(self.stages):
                self.status = "done"
            elif self.final_t is None and (
                self.need_plan or self.steps_since_plan >= self.options.replan_every
            ):
                self._backtrack(obs, rec)
                self._plan(obs, rec)
        t0 = stamp(clocks)
        command = self._command(obs)
        rec.stop("horizon", t0, clocks)
        self.steps_since_plan += 1
        rec.remaining = self.remaining
        rec.stop("total", start, clocks)
        return CycleOutput(command, rec)

    # -- stage progression and backtracking --------------------------------------------------
    def _at_subgoal(self, obs: Observation) -> bool:
        """The acting agents are within tolerance of the subgoal and at rest."""
        if self.subgoal is None:
            return False
        agents = list(self.stage.agents)
        err = np.abs(np.asarray(obs.q, float)[agents] - self.subgoal)
        tol = self.options.subgoal_tol
        speed = np.linalg.norm(np.asarray(obs.qd, float)[agents, :3], axis=1)
        return bool(
            err[:, :3].max() <= tol
            and err[:, 3].max() <= tol / self.options.theta_scale
            and speed.max() <= self.options.settle_speed
        )

    def _reach_rule(self) -> bool:
        """Whether the current stage completes by ReKep's rule (``completion="reached"``)."""
        node = self.task.nodes[self.stage.node]
        grasp = any(c.gripper == "close" for c in node.constraints)
        return self.options.completion == "reached" and not grasp

    def _start_final_move(self, obs: Observation) -> None:
        """Note when the final move of a stage completing by ReKep's rule begins.

        That is the first step at which every point of the path has been sent; re-planning
        stops until the stage ends, as ReKep's last, blocking ``execute_action``.
        """
        if self.final_t is not None or self.idx >= len(self.stages) or not self._reach_rule():
            return
        if self.traj is not None and self.retreat is None and self.traj.sent:
            self.final_t = obs.t

    def _reached(self, obs: Observation) -> bool:
        """ReKep's final move is over: within ``reach_tol`` of the subgoal, or timed out."""
        if self.final_t is None or self.subgoal is None:
            return False
        err = np.asarray(obs.q, float)[list(self.stage.agents)] - self.subgoal
        close = bool(
            np.linalg.norm(err[:, :3], axis=1).max() < self.options.reach_tol
            and np.abs(err[:, 3]).max() < self.options.reach_tol_theta
        )
        return close or obs.t - self.final_t >= self.options.reach_timeout

    def _node_holds(self, obs: Observation) -> bool:
        """The current stage's node constraints hold on the observed state."""
        stage = self.stage
        return all(
            c.violation(operand_vector(c, stage.agents, obs, self.offsets)) <= NUMERICAL_SLACK
            for c in self.task.nodes[stage.node].constraints
        )

    def _progress(self, obs: Observation, rec: CycleRecord) -> None:
        """Complete the stage (see ``completion``), then send its gripper command."""
        if self._reach_rule():
            if not self._reached(obs):
                return
        elif not (self._at_subgoal(obs) and self._node_holds(obs)):
            return
        stage = self.stage
        node = self.task.nodes[stage.node]
        for c in node.constraints:
            if c.gripper is not None:
                j = stage.agents[getattr(c, "actor_index", 0)]
                self.last_gripper[j] = np.asarray(obs.q[j], float).copy()
            if c.gripper == "close":
                self.closed[stage.agents[getattr(c, "actor_index", 0)]] = True
            elif c.gripper == "open":
                self._open(stage.agents[getattr(c, "actor_index", 0)])
        for e in self.task.edges:
            if e.source != stage.node:
                continue
            for c in e.constraints:
                if isinstance(c, Hold):
                    holder = stage.agents[c.actor_index]
                    kp = np.asarray(obs.keypoints[c.keypoint_name], float)
                    self.offsets[c.keypoint_name] = kp - np.asarray(obs.q[holder][:3], float)
                    self.held[c.keypoint_name] = holder
        rec.events.append(Progress(node=stage.node, agents=list(stage.agents), t=obs.t))
        self.idx += 1
        self._enter_stage()

    def _backtrack(self, obs: Observation, rec: CycleRecord) -> None:
        """Go back to the source stage of the earliest violated path constraint."""
        worst: tuple[int, str, tuple[int, ...], float, tuple[str, ...]] | None = None
        for e in self.stage.path_edges:
            actors = self.task.actors_of(self.task.nodes[e.source], self.assign)
            for c in e.constraints:
                viol = c.violation(operand_vector(c, actors, obs, self.offsets))
                if viol > self.options.backtrack_threshold and (
                    worst is None or self.rank[e.source] < worst[0]
                ):
                    edge = f"{e.source}->{e.target}"
                    worst = (self.rank[e.source], edge, actors, viol, e.held_keypoints)
        if worst is None:
            return
        target, edge, actors, viol, keypoints = worst
        for k in keypoints:
            self.held.pop(k, None)
        self.idx = target
        rec.events.append(
            Backtrack(node=self.stage.node, edge=edge, agents=list(actors), violation=viol, t=obs.t)
        )
        self._enter_stage()

    # -- subgoal and path --------------------------------------------------------------------
    def _plan(self, obs: Observation, rec: CycleRecord) -> None:
        """Solve the subgoal, then the path to it (``times``/``cpu`` ``waypoint``, ``timing``)."""
        clocks = self.clocks
        t0 = stamp(clocks)
        self._solve_subgoal(obs, rec)
        rec.stop("waypoint", t0, clocks)
        t0 = stamp(clocks)
        if self.subgoal is not None:
            self._solve_path(obs, rec)
            self._start_retreat(obs)
        rec.stop("timing", t0, clocks)
        rec.solves = 2 if self.subgoal is not None else 1
        self.first_iter = self.need_plan = False
        self.steps_since_plan = 0

    def _solve_subgoal(self, obs: Observation, rec: CycleRecord) -> None:
        stage = self.stage
        q = np.asarray(obs.q, float)
        prob = subgoals.build_subgoal_problem(
            self.plan_task, stage, self.assign, q, obs.keypoints, self.offsets, self.wp_options
        )
        x0 = prob.w_guess if self.first_iter or self.subgoal_x is None else self.subgoal_x
        box = subgoals.search_box(self.task, prob, q, obs.keypoints)
        res = solve(prob, x0, box, self.rng, self.solve_options, from_scratch=self.first_iter)
        if res.success:
            self.subgoal_x = res.x
            self.subgoal = np.array([prob.waypoint(res.x, j, stage.node) for j in stage.agents])
            self.fails = 0
            return
        rec.failures.append("waypoint")
        self.fails += 1
        if self.fails >= self.options.patience:
            self.status = "infeasible"
            self.reason = (
                f"no feasible subgoal for stage {stage.index} ({stage.node}) in "
                f"{self.fails} solves in a row (violation {res.violation:.3g})"
            )
            rec.events.append(Infeasible(reason=self.reason, t=obs.t))

    def _solve_path(self, obs: Observation, rec: CycleRecord) -> None:
        """Solve the path between the vertical segments and follow it to the subgoal.

        The path problem runs from each acting agent's lift point (or its configuration) to
        its approach point (or its subgoal), :meth:`_path_ends`; :meth:`_vertical` then adds
        the vertical segments around it, so no optimised point lies below the approach
        height next to a grasp or release subgoal.
        """
        assert self.subgoal is not None
        stage = self.stage
        q = np.asarray(obs.q, float)
        grip = any(c.gripper is not None for c in self.task.nodes[stage.node].constraints)
        start, end = q.copy(), self.subgoal.copy()
        for a, j in enumerate(stage.agents):
            if grip:
                self._note_column(j, q[j], self.subgoal[a])
            start[j], end[a] = self._path_ends(j, q[j], self.subgoal[a], grip)
        prob = paths.build_path_problem(
            self.plan_task,
            stage,
            self.assign,
            start,
            end,
            obs.keypoints,
            self.offsets,
            self.held,
            self.options.path_points,
            self.scale,
            self.options.smooth_weight,
            self.options.z_min,
        )
        previous = None if self.traj is None else self.traj.polylines
        x0 = paths.initial_point(prob, previous, self.metric)
        box = paths.search_box(prob)
        res = solve(prob, x0, box, self.rng, self.solve_options, from_scratch=self.first_iter)
        if not res.success:
            rec.failures.append("timing")
        inner = prob.points(res.x if res.success else x0)[:, 1:-1]
        lines = [
            self._vertical(
                j, np.vstack([q[j], inner[a], self.subgoal[a]]), self.subgoal[a] if grip else None
            )
            for a, j in enumerate(stage.agents)
        ]
        v0 = np.array(
            [
                paths.start_speed(obs.qd[j], line, self.metric)
                for j, line in zip(stage.agents, lines, strict=True)
            ]
        )
        self.traj = paths.Trajectory(
            obs.t, stage.agents, lines, v0, self.speed, self.accel, self.metric
        )

    def _path_ends(
        self, j: int, q: np.ndarray, goal: np.ndarray, grip: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        """Where agent ``j``'s path problem starts and ends, around its vertical segments.

        It starts at the lift point :meth:`_vertical` puts after ``q`` (``q`` when there is
        none) and, for a grasp or release subgoal ``W`` (``grip``), ends at the approach
        point ``W + (0, 0, h)`` (``W`` when the agent is already in its column). A path
        solved to ``W`` itself would carry the gripper, and what it holds, at ``W``'s
        height up to ``W`` and only then rise to the approach point: sideways into the
        body it is placed on or reaches down for.

        Args:
            j: The agent.
            q: ``(4,)`` its configuration.
            goal: ``(4,)`` its subgoal.
            grip: Whether the subgoal closes or opens its gripper.

        Returns:
            The start and end configurations of the path problem.
        """
        q, goal = np.asarray(q, float), np.asarray(goal, float)
        h = self.options.approach_height
        if h <= 0.0:
            return q, goal
        lift = self._lift(j, q, goal if grip else None)
        start = q if lift is None else lift
        if not grip or self._in_column(j, q, goal):
            return start, goal
        return start, goal + np.array([0.0, 0.0, h, 0.0])

    def _vertical(self, j: int, line: np.ndarray, grip_goal: np.ndarray | None) -> np.ndarray:
        """Agent ``j``'s polyline with its lift and approach points (``approach_height``).

        A gripper low over where it last grasped or released, or low beside the grasp or
        release subgoal it reaches for, first rises straight up (:meth:`_lift`); a path to
        a grasp or release subgoal ``W`` (``grip_goal``) ends with the vertical segment from
        ``W + (0, 0, h)``, unless the agent is already in that column.
        """
        h = self.options.approach_height
        if h <= 0.0:
            return line
        line = np.asarray(line, float)
        up = np.array([0.0, 0.0, h, 0.0])
        q, out = line[0], [line[0]]
        lift = self._lift(j, q, grip_goal)
        if lift is not None:
            out.append(lift)
        body = list(line[1:-1])
        if grip_goal is not None and not self._in_column(j, q, grip_goal):
            body.append(np.asarray(grip_goal, float) + up)
        return np.vstack([*out, *body, line[-1]])

    def _lift(self, j: int, q: np.ndarray, grip_goal: np.ndarray | None) -> np.ndarray | None:
        """Where agent ``j`` at ``q`` first rises straight up to, or ``None``.

        Low over where it last grasped or released
        (:func:`~goc_framework.planning.approach.lift_point`),
        or low beside the grasp or release subgoal ``grip_goal`` it is reaching for but out
        of its column: an arm nudged out of its descent, or whose subgoal moved with a
        pushed cube, rises before it moves sideways. Going straight for the approach point
        from down there dragged the open fingers through the cube.
        """
        h = self.options.approach_height
        lift = lift_point(q, self.last_gripper.get(j), h)
        if lift is None and grip_goal is not None and not self._in_column(j, q, grip_goal):
            lift = lift_point(q, grip_goal, h)
        return lift

    def _note_column(self, j: int, q: np.ndarray, goal: np.ndarray) -> None:
        """Record agent ``j`` at ``q`` as inside the column above its grasp or release ``goal``.

        Called once per re-plan, before :meth:`_path_ends` and :meth:`_vertical`, which ask
        :meth:`_in_column` (:func:`~goc_framework.planning.approach.in_column`).
        """
        h = self.options.approach_height
        if h > 0.0 and in_column(q, goal, h):
            self.entered[j] = np.asarray(goal, float).copy()

    def _in_column(self, j: int, q: np.ndarray, goal: np.ndarray) -> bool:
        """Whether agent ``j`` at ``q`` is on its way down to the grasp or release ``goal``.

        Inside the column above ``goal`` (:func:`~goc_framework.planning.approach.in_column`); and,
        once it has been inside during this stage (:meth:`_note_column`, for a subgoal
        within half :data:`~goc_framework.planning.approach.LIFT_RADIUS` of this one), anywhere
        within ``LIFT_RADIUS`` of it below the approach height. A Panda carrying a cube
        rings by about a centimetre, more than the column's radius; without this
        hysteresis each re-plan sent it back up, and it bobbed over the tower until the
        cube knocked the one below off.
        """
        h = self.options.approach_height
        if in_column(q, goal, h):
            return True
        entered = self.entered.get(j)
        same = entered is not None and np.linalg.norm(entered[:2] - goal[:2]) < LIFT_RADIUS / 2
        return bool(same) and in_column(q, goal, h, LIFT_RADIUS)

    # -- clearance ---------------------------------------------------------------------------
    def _start_retreat(self, obs: Observation) -> None:
        """Send the idle agents too close to the subgoal back towards their starts.

        Agent ``j`` outside the stage goes straight to the first point of the segment from
        its position to its start that is at least ``clearance`` from every acting
        agent's subgoal (:func:`goc_framework.planning.problems.clearance.first_clear`); the stage's
        agents hold still until every such retreat is done, so the stages stay sequential.
        An agent holding a keypoint the stage's node constraints read (the container a cup
        is poured into) stays: its retreat would carry the stage's target away, and the
        subgoal, re-solved from the observed keypoints, would chase it.
        """
        if self.retreat is not None or self.options.clearance <= 0 or self.subgoal is None:
            return
        q = np.asarray(obs.q, float)
        anchors = self._anchor_agents()
        agents, lines = [], []
        for j in range(self.task.num_agents):
            if j in self.stage.agents or j in anchors:
                continue
            park = first_clear(
                q[j, :3], self.home[j, :3], self.subgoal[:, :3], self.options.clearance
            )
            if float(np.linalg.norm(park - q[j, :3])) > self.options.subgoal_tol / 10.0:
                agents.append(j)
                lines.append(self._vertical(j, np.vstack([q[j], [*park, q[j, 3]]]), None))
        if agents:
            v0 = np.array(
                [
                    paths.start_speed(obs.qd[j], line, self.metric)
                    for j, line in zip(agents, lines, strict=True)
                ]
            )
            self.retreat = paths.Trajectory(
                obs.t, tuple(agents), lines, v0, self.speed, self.accel, self.metric
            )

    def _anchor_agents(self) -> set[int]:
        """The idle agents holding a keypoint that the current stage's node constraints read."""
        read = {k for c in self.task.nodes[self.stage.node].constraints for k in c.keypoints()}
        return {j for k, j in self.held.items() if k in read and j not in self.stage.agents}

    def _end_retreat(self, obs: Observation) -> None:
        """A retreat is done when its agents are at rest at their park points.

        Or at rest anywhere once its speed profile should long be over (``L / speed +
        2 speed / accel`` plus one second, ``L`` the longest retreat), so a park point the
        world does not let an agent reach cannot hold the sequence up.
        """
        if self.retreat is None:
            return
        q = np.asarray(obs.q, float)
        speed = np.linalg.norm(np.asarray(obs.qd, float)[list(self.retreat.agents), :3], axis=1)
        if speed.max() > self.options.settle_speed:
            return
        ends = np.array([line[-1, :3] for line in self.retreat.polylines])
        arrived = np.abs(q[list(self.retreat.agents), :3] - ends).max() <= self.options.subgoal_tol
        longest = max(
            float(np.linalg.norm(np.diff(line, axis=0) * self.metric, axis=1).sum())
            for line in self.retreat.polylines
        )
        overdue = (
            obs.t - self.retreat.t0 > longest / self.speed + 2.0 * self.speed / self.accel + 1.0
        )
        if arrived or overdue:
            self.retreat = None
            self.need_plan = True

    # -- the command -------------------------------------------------------------------------
    def _command(self, obs: Observation) -> Command:
        """Follow the path (acting agents); hold still (everyone else); clip to ``v_max``."""
        h, dt = self.options.horizon_steps, self.options.horizon_dt
        q = np.asarray(obs.q, float)
        pos = np.repeat(q[None], h, axis=0)
        moving = self.retreat if self.retreat is not None else self.traj
        if self.status == "running" and moving is not None:
            ts = obs.t + dt * np.arange(1, h + 1)
            for a, j in enumerate(moving.agents):
                pos[:, j] = moving.follow(a, q[j], ts)
        step_max = self.v_max * dt
        prev = q
        for k in range(h):
            pos[k] = prev + np.clip(pos[k] - prev, -step_max, step_max)
            prev = pos[k]
        vel = np.diff(np.concatenate([q[None], pos]), axis=0) / dt
        return Command(dt, pos, vel, self.closed.copy())


def _limits(value: Any) -> Any:
    """A list of numbers (``v_max``, ``a_max``) as a tuple of floats; anything else as it is.

    What is not a list of numbers is left to :class:`RekepOptions`, whose check names the
    option and what it takes.
    """
    if isinstance(value, Sequence) and not isinstance(value, str):
        items = tuple(value)
        real = all(isinstance(x, numbers.Real) and not isinstance(x, bool) for x in items)
        return tuple(float(x) for x in items) if real else items
    return value

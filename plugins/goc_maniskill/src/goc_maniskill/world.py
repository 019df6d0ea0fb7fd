"""The ManiSkill world (``env=maniskill``): Panda arms in SAPIEN, driven by GoC-MPC.

Each control period the planner's next task-space configuration ``q = (x, y, z, theta)`` of
every agent becomes joint targets through the joint-space step of
:mod:`goc_maniskill.joint_step` (joint limits, table clearance, arm-arm separation), sent in
``pd_joint_pos``. The TCP points down, rotated about the vertical by a yaw the world chooses
(aligned to the body the gripper approaches, kept while holding) and tilted by ``theta`` about
its own ``x`` axis. A gripper transition holds the arm still for ``grip_steps`` periods while
the fingers move. Success comes from the env's own ``evaluate()``.

Every observation's ``frames`` carry the arms' joint states under ``"robots"`` (agent name
-> :func:`robot_frame`), as a real robot's ``/joint_states`` would give them; with
``cameras`` also the env's camera images (:func:`goc_maniskill.frames.frames`).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from goc_framework.errors import ConfigError, GocError, choices
from goc_framework.interfaces.options import real_param
from goc_framework.interfaces.world import (
    Command,
    Evaluation,
    Observation,
    TrackingLimits,
    World,
    check_command,
)
from goc_framework.worlds import relocation
from goc_maniskill import disturbances
from goc_maniskill.binding import HOLD_RADIUS, Binding, arm_agents, bind
from goc_maniskill.joint_step import Bodies, JointStepOptions, JointStepSolver, build_joint_step
from goc_maniskill.kinematics import ARM_DOF, PandaArm
from goc_maniskill.orientation import GraspOrientation
from goc_maniskill.reach import panda_workspace

if TYPE_CHECKING:
    from collections.abc import Mapping

    from goc_framework.model.graph import TaskGraph
    from goc_framework.model.workspace import Workspace

logger = logging.getLogger(__name__)


MARGINS = {
    "min_distance": 0.1,
    "clearance": 0.25,
    "approach_height": 0.06,
    "grasp_settle": float("inf"),
    "plan_tol_scale": 0.2,
}
"""Planner margins for Panda arms [m]: grippers 14 cm apart (two hands), waiting
25 cm from another agent's waypoint, grasps and releases approached 6 cm from above, grasp
offsets following the cube for as long as it is held (fingers centre it, it slips), and
waypoints planned within a fifth of each tolerance (a gripper closing off-centre shifts the
cube by the difference, which a camera cannot see under the hand)."""


LOAD_BIAS_MAX = 0.1
"""Largest joint bias the load compensation adds to a setpoint [rad]."""
DEFAULT_BODY_RADIUS = 0.035
"""Sphere radius of a body whose size the world does not know (not one of our scenes) [m]."""
TOOL_LINK = "panda_hand_tcp"
"""The Panda's TCP link (ManiSkill's ``ee_link_name``), where ``Observation.q`` is taken."""
TOUCH_RADIUS = 0.02
"""An arm whose target is this close (horizontally) to bodies is reaching down to them (a
cube to grasp, a stack to place on) and may touch them; every other body is an obstacle
for its spheres [m]."""


MIN_CONTROL_DT = 1e-6
"""Shortest control period [s] (at 1e-308 s a step adds nothing to the clock)."""
MAX_CONTROL_DT = 10.0
"""Longest control period [s]."""


def control_period(control_freq: Any) -> float:
    """The world's ``control_dt``: one period of the env's ``control_freq`` [s].

    Raises:
        ParameterError: A period outside ``[1e-06, 10]`` s (a frequency of 0, below 0.1 Hz
            or above 1 MHz): an episode would never end, or jump seconds a step.
    """
    freq = real_param("env control_freq", control_freq, low=0.0, strict=True)
    name = f"control_dt (1 / the ManiSkill env's control_freq {freq:g} Hz)"
    return real_param(name, 1.0 / freq, low=MIN_CONTROL_DT, high=MAX_CONTROL_DT)


class ManiSkillWorld(World):
    """A ManiSkill environment with one Panda per agent (see the module docstring).

    Args:
        id: ManiSkill env id; ``None`` builds the task file's scene (``GocTaskScene-v1``).
        max_episode_steps: Overrides the env's step limit; ``None`` keeps it.
        control_mode: ``pd_joint_pos`` or ``pd_joint_pos_vel``.
        grip_steps: Control periods the arm holds still while the fingers move.
        yaw_radius: A gripper whose target lies within this horizontal distance of a free
            body takes that body's grasp orientation [m].
        video: Record an mp4 of every episode (ManiSkill's ``RecordEpisode``).
        video_dir: Where videos go (``run.py`` sets the run directory).
        render_size: Video frame size [px] (our envs).
        qd_max: Joint speed limit [rad/s].
        table_clearance: Arm spheres' clearance above the table [m].
        arm_clearance: Clearance between spheres of different arms [m].
        side_grasp: Body kinds to grasp from the side (``[cup]``); others top-down.
        margins: Lower bounds on the planner's margins (:attr:`World.margins`); ``None``
            for :data:`MARGINS`.
        sim_backend: SAPIEN simulation backend (``cpu``).
        render_backend: SAPIEN render backend (``cpu``: Mesa lavapipe).
        cameras: Put the env's RGB-D + segmentation camera images into
            ``Observation.frames`` (for ``perception=rgbd``; two cameras: about 0.13 s more
            per step here); ``None`` (the default): off here, and in ``goc run`` whether
            the perception source reads frames.
        load_gain: ``k`` of the load compensation (:meth:`_learn_load`); 0 turns it off.
        tracking_error: ``max_error`` of the :class:`~goc_framework.interfaces.world.
            TrackingLimits` [m]: a Panda lags a moving plan by up to 8 cm.
        tracking_time: Their ``max_time`` [s], the window an arm is judged over.
        tracking_travel: Their ``min_travel`` [m]: a Panda held still under a plan that
            restarts from rest each cycle is commanded about 4 cm/s.
        workspaces: Whether :attr:`workspaces` gives each Panda's region
            (:mod:`goc_maniskill.reach`) to the planner: ``True``, ``False``, or ``"auto"``
            (the default): for ManiSkill's own env ids (``id`` given), not for a scene built
            from the task file, whose task file's ``base``/``reach`` it was laid out for.

    Raises:
        ConfigError: A parameter has a bad value.
    """

    name = "maniskill"
    disturbance_kinds: Mapping[str, tuple[str, ...]] = disturbances.DISTURBANCES
    """The disturbances :meth:`disturb` applies, kind -> its parameters (``goc run`` checks
    a run's disturbances against it before the episode)."""
    goal_slack = 0.005  # the scene envs' GOAL_SLACK (goc_maniskill.envs, not imported here)

    def __init__(
        self,
        id: str | None = None,
        max_episode_steps: int | None = None,
        control_mode: str = "pd_joint_pos_vel",
        grip_steps: int = 6,
        yaw_radius: float = 0.06,
        video: bool = False,
        video_dir: str | None = None,
        render_size: int = 384,
        qd_max: float = 2.0,
        table_clearance: float = 0.01,
        arm_clearance: float = 0.02,
        margins: dict[str, float] | None = None,
        side_grasp: tuple[str, ...] | list[str] = (),
        sim_backend: str = "cpu",
        render_backend: str = "cpu",
        cameras: bool | None = None,
        load_gain: float = 0.5,
        tracking_error: float = 0.1,
        tracking_time: float = 2.0,
        tracking_travel: float = 0.06,
        workspaces: bool | str = "auto",
    ) -> None:
        modes = ("pd_joint_pos", "pd_joint_pos_vel")
        if control_mode not in modes:
            raise ConfigError(f"env.control_mode={control_mode!r}; valid: {choices(modes)}")
        if max_episode_steps is not None and int(max_episode_steps) < 1:
            raise ConfigError(f"env.max_episode_steps must be positive, got {max_episode_steps}")
        self.id = id
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.control_mode = control_mode
        self.grip_steps = int(grip_steps)
        self.yaw_radius = float(yaw_radius)
        self.video = bool(video)
        self.video_dir = video_dir
        self.render_size = int(render_size)
        self.step_options = JointStepOptions(
            qd_max=float(qd_max),
            table_clearance=float(table_clearance),
            arm_clearance=float(arm_clearance),
        )
        self.backends = (sim_backend, render_backend)
        self.cameras = bool(cameras)
        self.load_gain = float(load_gain)
        if not 0.0 <= self.load_gain <= 1.0:
            raise ConfigError(f"env.load_gain must be in [0, 1], got {load_gain}")
        try:
            self._tracking = TrackingLimits(
                max_error=float(tracking_error),
                max_time=float(tracking_time),
                min_travel=float(tracking_travel),
            )
        except (ConfigError, TypeError, ValueError) as exc:
            raise ConfigError(
                "env.tracking_error, env.tracking_time and env.tracking_travel must be "
                f"positive numbers, got {tracking_error!r}, {tracking_time!r}, "
                f"{tracking_travel!r}"
            ) from exc
        if not (workspaces == "auto" or isinstance(workspaces, bool)):
            raise ConfigError(f"env.workspaces={workspaces!r}; valid: auto, true, false")
        self.use_workspaces = workspaces
        self._last_obs: Any = None
        self._margins = dict(MARGINS if margins is None else margins)
        self.side_grasp = tuple(str(k) for k in side_grasp)
        self._env: Any = None
        self._key: tuple[Any, ...] | None = None
        self._task: TaskGraph | None = None
        self._over = False

    # -- set-up -----------------------------------------------------------------------------
    @property
    def env(self) -> Any:
        """The (unwrapped) ManiSkill env."""
        if self._env is None:
            raise GocError("the ManiSkill world has no env: call reset(task, seed) first")
        return self._env.unwrapped

    @property
    def margins(self) -> dict[str, float]:
        """Planner margins for Panda arms (:data:`MARGINS` unless configured)."""
        return dict(self._margins)

    @property
    def workspaces(self) -> dict[str, Workspace]:
        """Each Panda's region reachable in its grasp orientation (:mod:`goc_maniskill.reach`).

        Empty before :meth:`reset` and where ``env.workspaces`` leaves them out (by
        default, a scene built from the task file); the region of each robot model is
        computed once and placed at each robot's base pose.
        """
        task = self._task
        on = self.id is not None if self.use_workspaces == "auto" else self.use_workspaces
        if task is None or self._env is None or not on:
            return {}
        robots = [a.robot for a in arm_agents(self.env)]
        return {
            agent.name: panda_workspace(robot, arm.base_p, arm.base_r, arm.q_min, arm.q_max)
            for agent, robot, arm in zip(task.agents, robots, self.arms, strict=True)
        }

    @property
    def tracking_limits(self) -> TrackingLimits:
        """When an arm off its command is a fault (``env.tracking_*``)."""
        return self._tracking

    @property
    def episode_over(self) -> bool:
        """Whether the env's step limit ended the episode."""
        return self._over

    def enable_video(self, directory: str | Path) -> None:
        """Record videos of the following episodes into ``directory``."""
        self.video, self.video_dir = True, str(directory)
        self.close()

    def _make(self, task: TaskGraph) -> None:
        from goc_maniskill.envs import make_env

        key = (self.id, task.name, id(task), self.video, self.video_dir, self.cameras)
        if self._env is not None and key == self._key:
            return
        self.close()
        self._env = make_env(
            self.id,
            task,
            control_mode=self.control_mode,
            max_episode_steps=self.max_episode_steps,
            backends=self.backends,
            render_size=self.render_size,
            video_dir=self.video_dir if self.video else None,
            obs_mode="rgb+depth+segmentation" if self.cameras else "none",
        )
        self._key = key
        self.control_dt = control_period(self.env.control_freq)

    def reset(self, task: TaskGraph, seed: int) -> Observation:
        """Build (or reuse) the env for ``task`` and reset it with ``seed``.

        Raises:
            ConfigError: Unknown env id, robot count different from the task's agents, or
                a keypoint naming an actor the env does not have.
        """
        self._make(task)
        self._last_obs, _ = self._env.reset(seed=int(seed), options={"layout_seed": int(seed)})
        env = self.env
        agents = arm_agents(env)
        if len(agents) != task.num_agents:
            raise ConfigError(
                f"env {self.id or 'GocTaskScene-v1'} has {len(agents)} robot(s) but task "
                f"{task.name!r} has {task.num_agents} agent(s) ({choices(task.agent_index)})"
            )
        self.binding: Binding = bind(env, task)
        specs = getattr(env, "specs", [])
        self.kinds = {spec.name: spec.kind for spec in specs}
        self.body_radius = {spec.name: float(np.linalg.norm(spec.half)) for spec in specs}
        self.arms = [PandaArm(a.robot) for a in agents]
        self.grippers = self._grippers(len(agents))
        self.uids = list(env.agent.agents_dict) if hasattr(env.agent, "agents_dict") else None
        self._robot_specs = [robot_spec(a) for a in agents]
        qpos = self._qpos()
        self._check_start(qpos)
        self.rest = qpos.copy()
        states = [arm.state(q) for arm, q in zip(self.arms, qpos, strict=True)]
        bases = np.array([a.robot.pose.p[0, :2].cpu().numpy() for a in agents], float)
        self.grasp = GraspOrientation(
            np.stack([s.rot for s in states]), bases, self.yaw_radius, self.side_grasp
        )
        self.closed = np.zeros(task.num_agents, dtype=bool)
        self.start = {n: centre for n, (centre, _) in self.binding.poses().items()}
        self.draws = relocation.Draws.from_seed(seed)
        self.freeze = np.zeros(task.num_agents, dtype=int)
        self.bias = np.zeros((task.num_agents, 7))
        self.hold_qpos = qpos.copy()
        self.solver = JointStepSolver()
        self._task, self._steps, self._over = task, 0, False
        self.events: list[dict[str, Any]] = []
        return self._observe(states)

    def _check_start(self, qpos: np.ndarray) -> None:
        """Refuse arms that start outside their joint limits (the joint QP keeps them there).

        Raises:
            ConfigError: An arm's joint is outside its limits; names env, arm and joint.
        """
        for j, (arm, q) in enumerate(zip(self.arms, qpos, strict=True)):
            out = np.flatnonzero((q < arm.q_min - 1e-6) | (q > arm.q_max + 1e-6))
            if out.size:
                k = int(out[0])
                raise ConfigError(
                    f"env {self.id or 'GocTaskScene-v1'}: arm {j} starts outside its joint "
                    f"limits (joint {k + 1} at {q[k]:.3f} rad, limits [{arm.q_min[k]:.3f}, "
                    f"{arm.q_max[k]:.3f}]); the world drives arms from a start inside them"
                )

    def _grippers(self, m: int) -> list[bool]:
        """Per robot, whether its action ends with a gripper command.

        A ``panda_stick`` has none: its action is the arm's joints alone.
        """
        space = self._env.unwrapped.single_action_space
        spaces = list(space.spaces.values()) if hasattr(space, "spaces") else [space]
        arm = ARM_DOF * (2 if self.control_mode == "pd_joint_pos_vel" else 1)
        return [int(np.prod(sp.shape)) > arm for sp in spaces[:m]]

    # -- the loop ---------------------------------------------------------------------------
    def _qpos(self) -> np.ndarray:
        """The arms' joint positions ``(m, 7)`` [rad].

        Keeps every active joint's (fingers included [m]) for :meth:`_robots`.
        """
        self._qpos_all = [np.asarray(a.robot.get_qpos()[0], float) for a in arm_agents(self.env)]
        return np.stack([q[:ARM_DOF] for q in self._qpos_all])

    def _qvel(self) -> np.ndarray:
        """The arms' joint velocities ``(m, 7)`` [rad/s]; keeps every active joint's."""
        self._qvel_all = [np.asarray(a.robot.get_qvel()[0], float) for a in arm_agents(self.env)]
        return np.stack([qd[:ARM_DOF] for qd in self._qvel_all])

    def _robots(self) -> dict[str, dict[str, Any]]:
        """``frames["robots"]``: per agent, :func:`robot_frame` of the last fetched joints."""
        task = self._require_task()
        return {
            agent.name: robot_frame(spec, a.robot.pose, q, qd)
            for agent, spec, a, q, qd in zip(
                task.agents,
                self._robot_specs,
                arm_agents(self.env),
                self._qpos_all,
                self._qvel_all,
                strict=True,
            )
        }

    def _observe(self, states: list[Any]) -> Observation:
        qvel = self._qvel()
        q = np.zeros((len(states), 4))
        qd = np.zeros((len(states), 4))
        for j, s in enumerate(states):
            q[j] = [*s.tcp, self.grasp.theta(j, s.rot)]
            qd[j, :3] = s.jac[:3] @ qvel[j]
        kps = self.binding.positions(self.env)
        return Observation(
            t=self._steps * self.control_dt,
            q=q,
            qd=qd,
            gripper_closed=self.closed.copy(),
            keypoints=kps,
            keypoint_age=dict.fromkeys(kps, 0.0),
            frames={**(self._frames() if self.cameras else {}), "robots": self._robots()},
            tool_rotations=np.stack([np.asarray(s.rot, float) for s in states]),
        )

    def _frames(self) -> dict[str, Any]:
        """Camera images of the last env observation (see :func:`goc_maniskill.frames.frames`).

        The objects' sizes are read once per reset (a reset binds anew), bodies being rigid;
        the positions of the objects hidden from the cameras are ``frames["given"]``.
        """
        from goc_maniskill.frames import frames, given_positions, object_sizes

        specs = getattr(self.env, "specs", [])
        cached = getattr(self, "_sizes", None)
        if cached is None or cached[0] is not self.binding:
            self._sizes = (self.binding, object_sizes(self.binding.objects, specs))
        given = given_positions(self.env, self.binding.objects)
        return frames(self._last_obs, self.binding.objects, specs, self._sizes[1], given)

    def _targets(self, command: Command, states: list[Any]) -> np.ndarray:
        """Configurations wanted at ``t + control_dt`` (linear in the command's samples)."""
        pos = np.asarray(command.positions, float)
        cur = np.stack([[*s.tcp, self.grasp.theta(j, s.rot)] for j, s in enumerate(states)])
        times = command.dt * np.arange(0, pos.shape[0] + 1)
        samples = np.concatenate([cur[None], pos], axis=0)
        t = min(self.control_dt, times[-1])
        out = np.zeros_like(cur)
        for j in range(cur.shape[0]):
            for d in range(4):
                out[j, d] = np.interp(t, times, samples[:, j, d])
        return out

    def step(self, command: Command) -> Observation:
        """Track the command for one control period (see the module docstring).

        Raises:
            GocError: Called before :meth:`reset`, or the command has wrong shapes.
        """
        task = self._require_task()
        m = task.num_agents
        check_command(command, m)
        qpos = self._qpos()
        states = [arm.state(q) for arm, q in zip(self.arms, qpos, strict=True)]
        close = np.asarray(command.gripper_close, bool).reshape(m)
        for j in np.flatnonzero(close != self.closed):
            self.closed[j] = close[j]
            self.freeze[j] = self.grip_steps
            self.hold_qpos[j] = qpos[j]
            if not close[j]:
                self.grasp.opened(int(j), states[j].tcp)
        targets = self._targets(command, states)
        poses = self.binding.poses()
        points = self.binding.grasp_points(poses)
        held = Binding.held(points, states, self.closed)
        free = self._candidates(Binding.free_bodies(poses, held, self.kinds, points))
        self.grasp.update(targets, self.closed, free, np.stack([s.tcp for s in states]))
        rots = np.stack([self.grasp.rotation(j, targets[j, 3]) for j in range(m)])
        qp = build_joint_step(
            states,
            self.arms[0].radii,
            targets[:, :3],
            rots,
            (self.arms[0].q_min, self.arms[0].q_max),
            self.rest,
            self.control_dt,
            self.step_options,
            self._bodies(targets, states, poses, points),
        )
        try:
            goal = qpos + self.solver.solve(qp).reshape(m, 7)
        except GocError as exc:
            logger.warning("%s; arms hold their positions", exc)
            goal = qpos.copy()
        frozen = self.freeze > 0
        goal[frozen] = self.hold_qpos[frozen]
        self.freeze = np.maximum(self.freeze - 1, 0)
        self._send(goal + self.bias, qpos)
        self._steps += 1
        qpos = self._qpos()
        self._learn_load(goal, qpos)
        states = [arm.state(q) for arm, q in zip(self.arms, qpos, strict=True)]
        return self._observe(states)

    def _candidates(
        self, free: dict[str, tuple[np.ndarray, float, str]]
    ) -> dict[str, tuple[np.ndarray, float, str]]:
        """The free bodies that orient grippers: those that move (see :meth:`Binding.free_bodies`).

        A kinematic marker (a goal region flat on the table) is neither grasped nor in the
        fingers' way, so it neither aligns a gripper nor turns a held box a quarter turn.
        """
        return {n: b for n, b in free.items() if n.split("@")[0] in self.binding.dynamic}

    def _learn_load(self, goal: np.ndarray, qpos: np.ndarray) -> None:
        """Integrate the joint error left after a step into :attr:`bias` (integral action).

        Each step's setpoint is the measured ``qpos`` plus the step ``dq``, so under a steady
        load (a container held by its handle, a lever on the wrist) the PD controller's
        spring never builds up and the arm sinks at the speed its damping allows. The bias
        ``b <- clip(b + k (goal - qpos), +-b_max)``, with ``qpos`` measured after the step,
        adds back what the arm keeps falling short of (``k`` = ``load_gain``, ``b_max`` =
        :data:`LOAD_BIAS_MAX` [rad]).
        """
        if self.load_gain <= 0.0:
            return
        short = goal - qpos
        self.bias = np.clip(self.bias + self.load_gain * short, -LOAD_BIAS_MAX, LOAD_BIAS_MAX)

    def _bodies(
        self,
        targets: np.ndarray,
        states: list[Any],
        poses: dict[str, tuple[np.ndarray, float]],
        points: dict[str, list[np.ndarray]],
    ) -> Bodies:
        """The dynamic bodies as spheres; each arm may touch what it holds or reaches down for.

        Both count by the body's grasp points (its centre and its handles, ``points`` from
        :meth:`Binding.grasp_points`).
        """
        names = [n for n in poses if n in self.binding.dynamic]
        centres = np.array([poses[n][0] for n in names]).reshape(-1, 3)
        radii = np.array([self.body_radius.get(n, DEFAULT_BODY_RADIUS) for n in names])
        ignore = np.zeros((len(states), len(names)), dtype=bool)
        for j, s in enumerate(states):
            for i, n in enumerate(names):
                pts = np.asarray(points.get(n, [centres[i]]))
                near = self.closed[j] and np.linalg.norm(pts - s.tcp, axis=1).min() < HOLD_RADIUS
                below = np.linalg.norm(pts[:, :2] - targets[j, :2], axis=1).min() <= TOUCH_RADIUS
                ignore[j, i] = bool(near or below)  # what it holds; the stack it reaches down to
        return Bodies(centres, radii, ignore, self.arms[0].body_radii)

    def _send(self, goal: np.ndarray, qpos: np.ndarray) -> None:
        grip = np.where(self.closed, -1.0, 1.0)
        rows = []
        for j in range(goal.shape[0]):
            row = [goal[j]]
            if self.control_mode == "pd_joint_pos_vel":
                row.append((goal[j] - qpos[j]) / self.control_dt)
            if self.grippers[j]:
                row.append([grip[j]])
            rows.append(np.concatenate(row).astype(np.float32))
        action: Any = dict(zip(self.uids, rows, strict=True)) if self.uids else rows[0]
        self._last_obs, _, _, truncated, _ = self._env.step(action)
        self._over = bool(np.asarray(truncated).any())

    def settle(self, extra_steps: int = 10) -> None:
        """Hold the arms still until pending gripper transitions end, plus ``extra_steps``."""
        task = self._require_task()
        steps = int(self.freeze.max(initial=0)) + int(extra_steps)
        qpos = self._qpos()
        for _ in range(steps):
            if self._over:
                break
            self._send(qpos + self.bias, qpos)
            self._steps += 1
        self.freeze[:] = 0
        logger.debug("settled %s for %d steps", task.name, steps)

    # -- verdict and disturbances -------------------------------------------------------------
    def evaluate(self) -> Evaluation:
        """The env's own ``evaluate()``."""
        self._require_task()
        info = {k: _plain(v) for k, v in self.env.evaluate().items()}
        success = bool(info.get("success", False))
        reason = "" if success else _reason(info)
        return Evaluation(success, reason, info)

    def disturb(self, kind: str, **params: Any) -> dict[str, Any]:
        """Apply a disturbance.

        Kinds: ``knock_out``, ``push``, ``move_object``, ``move_goal``, ``relocate``; see
        :mod:`goc_maniskill.disturbances` for their parameters.

        Raises:
            ConfigError: Unknown kind, parameter, agent, object or keypoint.
        """
        task = self._require_task()
        event = disturbances.apply(self, task, kind, params)
        event.update(t=self._steps * self.control_dt, kind=kind)
        logger.info("disturbance %s", event)
        return event

    def _require_task(self) -> TaskGraph:
        if self._task is None:
            raise GocError("the ManiSkill world has no task: call reset(task, seed) first")
        return self._task

    def close(self) -> None:
        """Close the env; a recorded video becomes ``<video_dir>/video.mp4``."""
        if self._env is not None:
            self._env.close()
            if self.video and self.video_dir:
                _name_video(Path(self.video_dir))
        self._env, self._key = None, None


def robot_spec(agent: Any) -> dict[str, Any]:
    """What stays the same of a ManiSkill agent's arm: its URDF, joint names and TCP link.

    Args:
        agent: A ManiSkill agent (``mani_skill.agents.robots.panda.Panda`` or a variant).

    Returns:
        ``{"urdf": path, "names": active joint names (qpos order), "tool_link": link}``.
    """
    return {
        "urdf": str(Path(agent.urdf_path).resolve()),
        "names": [j.name for j in agent.robot.get_active_joints()],
        "tool_link": str(getattr(agent, "ee_link_name", TOOL_LINK)),
    }


def robot_frame(
    spec: dict[str, Any], base: Any, qpos: np.ndarray, qvel: np.ndarray
) -> dict[str, Any]:
    """One agent's entry of ``frames["robots"]``.

    Args:
        spec: :func:`robot_spec` of the agent.
        base: The robot's root pose (a ManiSkill ``Pose``, batch of one).
        qpos: Every active joint's position (revolute [rad], prismatic [m]).
        qvel: Their velocities [rad/s, m/s].

    Returns:
        ``{"urdf": path, "base": (3, 4) [R | t] of the base link in the world [m],
        "joints": {name: position}, "velocities": {name: velocity}, "tool_link": link}``.
    """
    pose = np.asarray(base.to_transformation_matrix()[0].cpu(), float)[:3]
    names = spec["names"]
    return {
        "urdf": spec["urdf"],
        "base": pose,
        "joints": dict(zip(names, qpos.tolist(), strict=True)),
        "velocities": dict(zip(names, qvel.tolist(), strict=True)),
        "tool_link": spec["tool_link"],
    }


def _name_video(directory: Path) -> None:
    """Rename RecordEpisode's numbered mp4 files: the last one to ``video.mp4``."""
    numbered = sorted(directory.glob("[0-9]*.mp4"), key=lambda p: int(p.stem))
    if numbered:
        numbered[-1].replace(directory / "video.mp4")


def _plain(value: Any) -> Any:
    """A tensor of one element as a Python number or bool; other values unchanged."""
    try:
        arr = np.asarray(value.cpu() if hasattr(value, "cpu") else value)
    except (TypeError, ValueError):
        return value
    if arr.size == 1:
        return arr.reshape(()).item()
    return arr.tolist()


def _reason(info: dict[str, Any]) -> str:
    failed = [k for k, v in info.items() if isinstance(v, bool) and not v and k != "success"]
    return "env evaluate(): " + (", ".join(f"{k}=False" for k in failed) or "success=False")

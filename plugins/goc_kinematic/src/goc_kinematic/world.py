"""The kinematic world: free-flying grippers and rigid boxes on a table, in pure numpy.

Task Description:
    ``M`` grippers with configurations ``q = (x, y, z, theta)`` (position [m], tilt of the
    held object about the gripper's ``x`` axis [rad]) track the planner's commanded
    configurations under velocity and acceleration limits. A closing gripper grasps the
    nearest free object whose centroid, or a keypoint with an ``offset`` on it (a handle),
    lies within ``grasp_radius``; the object then moves rigidly with it. An opening gripper
    releases its object, which drops straight down and rests on the table or on the highest
    object below its footprint. No collisions.
    A cloth (``kind: cloth``, :mod:`goc_kinematic.cloth`) is a mass-spring grid on the
    table; a gripper grasps its nearest particle (and the layers folded onto it), which then
    follows the gripper; released particles fall. Cloth and boxes do not touch.
    With ``cameras`` every observation carries RGB-D + segmentation frames
    (:mod:`goc_kinematic.views`).

Randomizations:
    Each object's ``x, y`` is jittered uniformly by ``+-jitter`` [m] (its ``scene.objects``
    entry), resampled while footprints that did not overlap nominally would overlap; a
    cloth's centre likewise (drawn after the boxes).

Success Conditions:
    Nothing is held, every object rests on a support (a cloth: at rest), and every
    ``task.goal`` constraint holds on the true keypoint positions.

Records:
    ``evaluate().info["sync_gap_s"]``: for every node with several actors that releases,
    the spread of the times its agents arrived at their release points (each arrival: the
    start of the last stretch within :data:`ARRIVED` of the point before the gripper opened).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from goc_framework.errors import ConfigError, GocError, choices
from goc_framework.interfaces.options import integer_param, real_param
from goc_framework.interfaces.world import (
    Command,
    Evaluation,
    Observation,
    World,
    agent_index,
    check_disturbance,
)
from goc_framework.worlds import relocation
from goc_kinematic import checks, motion, scene, verdict
from goc_kinematic.cloth import Cloth, parse_cloth, place_cloth
from goc_kinematic.disturbances import DISTURBANCES, knock_out, move_object
from goc_kinematic.state import State
from goc_kinematic.sync import SyncRecord
from goc_kinematic.views import EYES, SceneView, make_cameras

if TYPE_CHECKING:
    from goc_framework.model.graph import TaskGraph

logger = logging.getLogger(__name__)

SETTLE_TIME = 5.0
"""Longest a cloth is left to come to rest before the verdict [s]."""
MIN_CONTROL_DT = 1e-6
"""Shortest step [s]: at 1e-308 s a step adds nothing to the clock and an episode never
ends; 1 us already makes a minute of world time 6e7 steps (``goc run`` caps the steps)."""
MAX_CONTROL_DT = 10.0
"""Longest step [s]: past that the arms jump their whole reach in one step."""


class KinematicWorld(World):
    """Free-flying grippers and rigid axis-aligned boxes (see the module docstring).

    Args:
        control_dt: Time one step advances [s].
        v_max: Velocity limits ``(x, y, z, theta)`` [m/s, rad/s].
        a_max: Acceleration limits ``(x, y, z, theta)`` [m/s^2, rad/s^2].
        grasp_radius: Largest gripper-to-centroid distance of a grasp [m].
        table_height: Height of the table surface [m].
        home_height: Initial gripper height ``z`` [m] (world frame).
        home_inset: Horizontal distance of the initial gripper position from the agent's
            base toward the table centre [m].
        cameras: Put RGB-D + segmentation frames into every observation (for
            ``perception=rgbd`` / ``klt``); ``None`` (the default): off here, and in
            ``goc run`` whether the perception source reads frames.
        camera_size: Width and height of each camera image [px], an integer in
            ``[16, 2048]`` (:data:`~goc_kinematic.checks.MAX_CAMERA_SIZE`).
        num_cameras: 1 (``front``) or 2 (and ``back``).
        cloth_substeps: Position-based substeps of a cloth per step, an integer in
            ``[1, 100]`` (:data:`~goc_kinematic.checks.MAX_CLOTH_ITERATIONS`).
        cloth_sweeps: Spring sweeps per cloth substep, an integer in ``[1, 100]``.

    ``control_dt`` is a number in ``[1e-06, 10]`` [s] (:data:`MIN_CONTROL_DT`,
    :data:`MAX_CONTROL_DT`), ``grasp_radius`` a finite number > 0, ``v_max`` and ``a_max``
    4 of them, ``table_height`` finite, ``home_height`` above ``table_height`` and
    ``home_inset`` >= 0; ``cameras`` is ``true``, ``false`` or ``null`` (checked whether or
    not the cameras are on, like ``camera_size`` and ``num_cameras``).

    Raises:
        ParameterError: A parameter out of its range or of the wrong type, named as the
            world knows it (``control_dt must be a finite number > 0, got 0``;
            :func:`goc_framework.registry.create` names it ``env.control_dt``).
    """

    name = "kinematic"
    disturbance_kinds: Mapping[str, tuple[str, ...]] = DISTURBANCES
    """The disturbances :meth:`disturb` applies, kind -> its parameters (``goc run`` checks
    a run's disturbances against it before the episode)."""

    def __init__(
        self,
        control_dt: float = 0.05,
        v_max: Sequence[float] = (0.6, 0.6, 0.6, 2.0),
        a_max: Sequence[float] = (3.0, 3.0, 3.0, 10.0),
        grasp_radius: float = 0.025,
        table_height: float = 0.0,
        home_height: float = 0.2,
        home_inset: float = 0.3,
        cameras: bool | None = None,
        camera_size: int = 128,
        num_cameras: int = 1,
        cloth_substeps: int = 2,
        cloth_sweeps: int = 4,
    ) -> None:
        checks.number("control_dt", control_dt)  # > 0 first, then its range [s]
        self.control_dt = real_param(
            "control_dt", control_dt, low=MIN_CONTROL_DT, high=MAX_CONTROL_DT
        )
        self.v_max = checks.positive_vector("v_max", v_max)
        self.a_max = checks.positive_vector("a_max", a_max)
        self.grasp_radius = checks.number("grasp_radius", grasp_radius)
        self.table_height = checks.number("table_height", table_height, minimum=None)
        self.home_height = checks.number(
            "home_height", home_height, minimum=self.table_height, bound="table_height"
        )
        self.home_inset = checks.number("home_inset", home_inset, strict=False)
        self.cameras = bool(checks.cameras(cameras))
        size = integer_param("camera_size", camera_size, low=16, high=checks.MAX_CAMERA_SIZE)
        count = checks.camera_count(num_cameras, EYES)
        self._cameras = make_cameras(size, count, self.table_height) if self.cameras else []
        most = checks.MAX_CLOTH_ITERATIONS
        self.cloth_substeps = integer_param("cloth_substeps", cloth_substeps, low=1, high=most)
        self.cloth_sweeps = integer_param("cloth_sweeps", cloth_sweeps, low=1, high=most)
        self._view: SceneView | None = None
        self._corners: dict[str, tuple[str, int]] = {}
        self._sync = SyncRecord(None)
        self._task: TaskGraph | None = None
        self._state = State(
            np.zeros((0, 4)),
            np.zeros((0, 4)),
            np.zeros(0, dtype=bool),
            np.zeros((0, 2)),
            {},
            self.table_height,
        )
        self._fixed: dict[str, np.ndarray] = {}
        self._tracked: dict[str, str] = {}
        self._offsets: dict[str, np.ndarray] = {}
        self._steps = 0

    @property
    def time(self) -> float:
        """World time [s]."""
        return self._steps * self.control_dt

    @property
    def objects(self) -> dict[str, np.ndarray]:
        """Object name -> centre [m] (copies)."""
        return {n: b.centre.copy() for n, b in self._state.bodies.items()}

    @property
    def cloths(self) -> dict[str, Cloth]:
        """Cloth name -> cloth (the live state)."""
        return self._state.cloths

    @property
    def held_by(self) -> dict[str, int | None]:
        """Object name -> index of the agent holding it, or ``None``."""
        return {n: self._state.holder.get(n) for n in self._state.bodies}

    def reset(self, task: TaskGraph, seed: int) -> Observation:
        """Build the scene of ``task`` with jitter drawn from ``seed``.

        Raises:
            ConfigError: ``scene.objects`` is missing or invalid, or a keypoint or goal
                constraint names something that does not exist.
        """
        specs, cloth_specs = _object_specs(task)
        rng = np.random.default_rng(seed)
        bodies = scene.place_objects(specs, rng, self.table_height)
        cloths = {c.name: place_cloth(c, rng, self.table_height) for c in cloth_specs}
        fixed, tracked, corners = _resolve_keypoints(task, bodies, cloths)
        verdict.check_goal(task.goal, task.keypoints)
        self._fixed, self._tracked, self._corners = fixed, tracked, corners
        q, bases = motion.home_configurations(task.agents, self.home_height, self.home_inset)
        closed = np.zeros(task.num_agents, dtype=bool)
        self._state = State(q, np.zeros_like(q), closed, bases, bodies, self.table_height)
        self._state.cloths = cloths
        self._offsets = _keypoint_offsets(task, tracked, bodies)
        for k, r in self._offsets.items():
            self._state.grasp_points.setdefault(tracked[k], []).append(r)
        self._view = SceneView(self._cameras, self._state, seed) if self.cameras else None
        self._sync = SyncRecord(task)
        self._sync.visit(0.0, q)
        self._steps = 0
        self._task = task
        self._start = {n: b.centre.copy() for n, b in bodies.items()}
        self._draws = relocation.Draws.from_seed(seed)
        return self._observe()

    def step(self, command: Command) -> Observation:
        """Apply the gripper commands, then track ``command.positions[0]`` for one step.

        Gripper transitions act at the current configurations (those the planner observed).

        Raises:
            GocError: Called before :meth:`reset`, or the command has wrong shapes.
        """
        self._require_task()
        st = self._state
        target, close = checks.command_targets(command, st.q.shape[0])
        if self._sync.wanted and np.any(st.closed & ~close):
            opening = np.flatnonzero(st.closed & ~close)
            self._sync.released(self.time, {int(j): self._held_keypoints(int(j)) for j in opening})
        st.apply_grippers(close, self.grasp_radius)
        q0 = st.q
        st.q, st.qd = motion.track(st.q, st.qd, target, self.v_max, self.a_max, self.control_dt)
        st.carry()
        for cloth in st.cloths.values():
            cloth.step(self.control_dt, q0, st.q, self.cloth_substeps, self.cloth_sweeps)
        self._steps += 1
        if self._sync.wanted:
            self._sync.visit(self.time, st.q)
        return self._observe()

    def settle(self) -> None:
        """Let every free cloth come to rest (at most :data:`SETTLE_TIME` of simulation)."""
        for cloth in self._state.cloths.values():
            if not cloth.pins:
                cloth.relax(self.control_dt, self.cloth_substeps, self.cloth_sweeps, SETTLE_TIME)

    def evaluate(self) -> Evaluation:
        """Judge the true state (see the module docstring)."""
        task = self._require_task()
        held = [(n, task.agents[j].name) for n, j in self._state.held()]
        unsettled = self._state.unsettled() + [
            n for n, c in self._state.cloths.items() if not c.pins and not c.at_rest()
        ]
        out = verdict.judge(task.goal, self._keypoints(), held, unsettled)
        out.info["sync_gap_s"] = self._sync.gaps(task)
        out.info["sync_arrival_s"] = {
            v: {task.agents[j].name: t for j, t in times.items()}
            for v, times in self._sync.arrivals(task).items()
        }
        return out

    def disturb(self, kind: str, **params: Any) -> dict[str, Any]:
        """Apply a disturbance.

        Kinds: ``knock_out`` (``agent``: index or name, default the first agent holding
        something; ``displacement``: ``[dx, dy]`` [m] from the gripper, default 0.15 m
        sideways to the agent's base -> centre line), ``move_object`` (``object``;
        ``position`` ``[x, y, z]`` or ``delta`` ``[dx, dy, dz]`` [m]) and ``relocate``
        (``object``, default one untouched body drawn at random; ``region``,
        ``min_shift``, ``clearance``: see :mod:`goc_framework.worlds.relocation`; the spot is
        drawn from the episode seed). The object is detached (its gripper stays closed)
        and dropped onto its support.

        Returns:
            ``{"t", "kind", "applied", "agent", "object", "position"}``.

        Raises:
            ConfigError: Unknown kind, parameter, agent or object, or a bad value.
        """
        self._require_task()
        check_disturbance(kind, params, DISTURBANCES)
        if kind == "knock_out":
            return self._knock_out(params.get("agent"), params.get("displacement"))
        if kind == "relocate":
            return self._relocate(params)
        return self._move_object(params.get("object"), params.get("position"), params.get("delta"))

    def _require_task(self) -> TaskGraph:
        if self._task is None:
            raise GocError("the kinematic world has no task: call reset(task, seed) first")
        return self._task

    def _keypoints(self) -> dict[str, np.ndarray]:
        st = self._state
        out = {k: p.copy() for k, p in self._fixed.items()}
        for k, o in self._tracked.items():
            out[k] = st.bodies[o].centre.copy() if o in st.bodies else st.cloths[o].centre
            if k in self._offsets:
                out[k] = out[k] + self._offsets[k]
        out.update({k: st.cloths[c].x[i].copy() for k, (c, i) in self._corners.items()})
        return out

    def _held_keypoints(self, j: int) -> set[str]:
        """The keypoints that move with gripper ``j`` (its objects, its cloth corners)."""
        st = self._state
        held = set(st.held_by_agent(j))
        out = {k for k, o in self._tracked.items() if o in held}
        for k, (c, i) in self._corners.items():
            if st.cloths[c].pins.get(i, (None,))[0] == j:
                out.add(k)
        return out

    def _observe(self) -> Observation:
        st, kps = self._state, self._keypoints()
        return Observation(
            t=self.time,
            q=st.q.copy(),
            qd=st.qd.copy(),
            gripper_closed=st.closed.copy(),
            keypoints=kps,
            keypoint_age=dict.fromkeys(kps, 0.0),
            frames=self._view.frames(st) if self._view is not None else {},
        )

    def _agent(self, agent: Any) -> int:
        """An agent index from an index or a name."""
        return agent_index(self._require_task(), agent)

    def _event(self, kind: str, agent: int | None, name: str) -> dict[str, Any]:
        task = self._require_task()
        event = {
            "t": self.time,
            "kind": kind,
            "applied": bool(name),
            "agent": task.agents[agent].name if agent is not None else None,
            "object": name,
            "position": self._state.bodies[name].centre.tolist() if name else [],
        }
        logger.info("disturbance %s", event)
        return event

    def _knock_out(self, agent: Any, displacement: Any) -> dict[str, Any]:
        holders = sorted(set(self._state.holder.values()))
        j = self._agent(agent) if agent is not None else (holders[0] if holders else None)
        if j is None:
            return self._event("knock_out", None, "")
        shift = None if displacement is None else scene.vector(displacement, 2, "displacement")
        return self._event("knock_out", j, knock_out(self._state, j, shift))

    def _move_object(self, name: Any, position: Any, delta: Any) -> dict[str, Any]:
        bodies = self._state.bodies
        if name not in bodies:
            raise ConfigError(f"move_object: unknown object {name!r}; valid: {choices(bodies)}")
        if (position is None) == (delta is None):
            raise ConfigError("move_object needs exactly one of 'position' or 'delta'")
        if position is not None:
            centre = scene.vector(position, 3, "move_object position")
        else:
            centre = bodies[name].centre + scene.vector(delta, 3, "move_object delta")
        return self._event("move_object", move_object(self._state, name, centre), name)

    def _relocate(self, params: dict[str, Any]) -> dict[str, Any]:
        task = self._require_task()
        st = self._state
        centres = {n: b.centre for n, b in st.bodies.items()}
        keep = list(self._fixed.values())
        drawn = relocation.choose(
            self._draws, params, centres, self._start, set(st.holder), task.agents, keep
        )
        if drawn is None:
            return self._event("relocate", None, "")
        name, xy = drawn
        centre = np.array([*xy, centres[name][2]])
        return self._event("relocate", move_object(st, name, centre), name)


def _object_specs(task: TaskGraph) -> tuple[list[scene.ObjectSpec], list[Any]]:
    """The task's ``scene.objects`` as boxes and cloths.

    Raises:
        ConfigError: There are none but keypoints need them.
    """
    objects = (task.scene or {}).get("objects")
    if objects is not None:
        if not isinstance(objects, dict):
            return scene.parse_objects(objects), []
        cloths = {
            n: e for n, e in objects.items() if isinstance(e, dict) and e.get("kind") == "cloth"
        }
        boxes = {n: e for n, e in objects.items() if n not in cloths}
        return scene.parse_objects(boxes), [parse_cloth(str(n), e) for n, e in cloths.items()]
    needed = sorted({k.object for k in task.keypoints.values() if k.object is not None})
    if needed:
        raise ConfigError(
            f"task {task.name!r}: keypoints track objects {needed}, but the "
            "kinematic world needs `scene.objects` (name -> kind, size, "
            "position) to build them"
        )
    return [], []


def _keypoint_offsets(
    task: TaskGraph, tracked: dict[str, str], bodies: dict[str, scene.Body]
) -> dict[str, np.ndarray]:
    """Keypoint -> ``r_o`` [m] of the tracked keypoints with an ``offset``.

    The kinematic world's bodies keep their axes aligned with the world's (no yaw; a tilt
    only turns what a gripper holds), so ``r_o`` is also the world offset.

    Raises:
        ConfigError: An offset keypoint tracks a cloth.
    """
    out: dict[str, np.ndarray] = {}
    for k, spec in task.keypoints.items():
        if spec.offset is None or k not in tracked:
            continue
        if tracked[k] not in bodies:
            raise ConfigError(
                f"keypoint {k!r}: an `offset` needs a rigid body, and {tracked[k]!r} is a cloth"
            )
        out[k] = np.asarray(spec.offset, float).copy()
    return out


def _resolve_keypoints(
    task: TaskGraph, bodies: dict[str, scene.Body], cloths: dict[str, Cloth]
) -> tuple[dict[str, np.ndarray], dict[str, str], dict[str, tuple[str, int]]]:
    """Split the task's keypoints into fixed points, centroids and cloth corners.

    Returns:
        Fixed keypoint -> position, object (or cloth) keypoint -> object, and cloth corner
        keypoint -> ``(cloth, particle)``.
    """
    fixed: dict[str, np.ndarray] = {}
    tracked: dict[str, str] = {}
    corners: dict[str, tuple[str, int]] = {}
    for name, spec in task.keypoints.items():
        if spec.corner is not None:
            if spec.object not in cloths:
                raise ConfigError(
                    f"keypoint {name!r}: a `corner` needs a cloth object, got "
                    f"{spec.object!r}; cloths in the scene: {choices(cloths)}"
                )
            corners[name] = (spec.object, cloths[spec.object].corner(*spec.corner))
        elif spec.object is not None:
            if spec.object not in bodies and spec.object not in cloths:
                raise ConfigError(
                    f"keypoint {name!r} tracks unknown object {spec.object!r}; "
                    f"scene objects: {choices([*bodies, *cloths])}"
                )
            tracked[name] = spec.object
        elif spec.position is not None:
            fixed[name] = scene.vector(spec.position, 3, f"keypoint {name!r} position")
        else:
            raise ConfigError(f"keypoint {name!r} has neither an object nor a position")
    return fixed, tracked, corners

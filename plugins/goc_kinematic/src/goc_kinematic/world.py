"""The kinematic world: free-flying grippers and rigid boxes on a table, in pure numpy.

Task Description:
    ``M`` grippers with configurations ``q = (x, y, z, theta)`` (position [m], tilt of the
    held object about the gripper's ``x`` axis [rad]) track the planner's commanded
    configurations under velocity and acceleration limits. A closing gripper grasps the
    nearest free object whose centroid lies within ``grasp_radius``; the object then moves
    rigidly with it. An opening gripper releases its object, which drops straight down and
    rests on the table or on the highest object below its footprint. No collisions.

Randomizations:
    Each object's ``x, y`` is jittered uniformly by ``+-jitter`` [m] (its ``scene.objects``
    entry), resampled while footprints that did not overlap nominally would overlap.

Success Conditions:
    Nothing is held, every object rests on a support, and every ``task.goal`` constraint
    holds on the true keypoint positions.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from goc_framework.errors import ConfigError, GocError, choices
from goc_framework.world import (
    Command,
    Evaluation,
    Observation,
    World,
    agent_index,
    check_disturbance,
)
from goc_kinematic import checks, motion, scene, verdict
from goc_kinematic.disturbances import DISTURBANCES, knock_out, move_object
from goc_kinematic.state import State

if TYPE_CHECKING:
    from goc_framework.graph import TaskGraph

logger = logging.getLogger(__name__)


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

    Raises:
        ConfigError: A parameter is not a (positive) number or not a 4-vector.
    """

    name = "kinematic"

    def __init__(
        self,
        control_dt: float = 0.05,
        v_max: Sequence[float] = (0.6, 0.6, 0.6, 2.0),
        a_max: Sequence[float] = (3.0, 3.0, 3.0, 10.0),
        grasp_radius: float = 0.025,
        table_height: float = 0.0,
        home_height: float = 0.2,
        home_inset: float = 0.3,
    ) -> None:
        self.control_dt = checks.number("control_dt", control_dt)
        self.v_max = checks.positive_vector("v_max", v_max)
        self.a_max = checks.positive_vector("a_max", a_max)
        self.grasp_radius = checks.number("grasp_radius", grasp_radius)
        self.table_height = checks.number("table_height", table_height, minimum=None)
        self.home_height = checks.number("home_height", home_height, minimum=self.table_height)
        self.home_inset = checks.number("home_inset", home_inset, strict=False)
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
    def held_by(self) -> dict[str, int | None]:
        """Object name -> index of the agent holding it, or ``None``."""
        return {n: self._state.holder.get(n) for n in self._state.bodies}

    def reset(self, task: TaskGraph, seed: int) -> Observation:
        """Build the scene of ``task`` with jitter drawn from ``seed``.

        Raises:
            ConfigError: ``scene.objects`` is missing or invalid, or a keypoint or goal
                constraint names something that does not exist.
        """
        specs = _object_specs(task)
        bodies = scene.place_objects(specs, np.random.default_rng(seed), self.table_height)
        fixed, tracked = _resolve_keypoints(task, bodies)
        verdict.check_goal(task.goal, task.keypoints)
        self._fixed, self._tracked = fixed, tracked
        q, bases = motion.home_configurations(task.agents, self.home_height, self.home_inset)
        closed = np.zeros(task.num_agents, dtype=bool)
        self._state = State(q, np.zeros_like(q), closed, bases, bodies, self.table_height)
        self._steps = 0
        self._task = task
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
        st.apply_grippers(close, self.grasp_radius)
        st.q, st.qd = motion.track(st.q, st.qd, target, self.v_max, self.a_max, self.control_dt)
        st.carry()
        self._steps += 1
        return self._observe()

    def evaluate(self) -> Evaluation:
        """Judge the true state (see the module docstring)."""
        task = self._require_task()
        held = [(n, task.agents[j].name) for n, j in self._state.holder.items()]
        return verdict.judge(task.goal, self._keypoints(), held, self._state.unsettled())

    def disturb(self, kind: str, **params: Any) -> dict[str, Any]:
        """Apply a disturbance.

        Kinds: ``knock_out`` (``agent``: index or name, default the first agent holding
        something; ``displacement``: ``[dx, dy]`` [m] from the gripper, default 0.15 m
        sideways to the agent's base -> centre line) and ``move_object`` (``object``;
        ``position`` ``[x, y, z]`` or ``delta`` ``[dx, dy, dz]`` [m]). The object is detached
        (its gripper stays closed) and dropped onto its support.

        Returns:
            ``{"t", "kind", "applied", "agent", "object", "position"}``.

        Raises:
            ConfigError: Unknown kind, parameter, agent or object, or a bad value.
        """
        self._require_task()
        check_disturbance(kind, params, DISTURBANCES)
        if kind == "knock_out":
            return self._knock_out(params.get("agent"), params.get("displacement"))
        return self._move_object(params.get("object"), params.get("position"), params.get("delta"))

    def _require_task(self) -> TaskGraph:
        if self._task is None:
            raise GocError("the kinematic world has no task: call reset(task, seed) first")
        return self._task

    def _keypoints(self) -> dict[str, np.ndarray]:
        out = {k: p.copy() for k, p in self._fixed.items()}
        out.update({k: self._state.bodies[o].centre.copy() for k, o in self._tracked.items()})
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


def _object_specs(task: TaskGraph) -> list[scene.ObjectSpec]:
    """The task's ``scene.objects``, or a ConfigError when its keypoints need them."""
    objects = (task.scene or {}).get("objects")
    if objects is not None:
        return scene.parse_objects(objects)
    needed = sorted({k.object for k in task.keypoints.values() if k.object is not None})
    if needed:
        raise ConfigError(
            f"task {task.name!r}: keypoints track objects {needed}, but the "
            "kinematic world needs `scene.objects` (name -> kind, size, "
            "position) to build them"
        )
    return []


def _resolve_keypoints(
    task: TaskGraph, bodies: dict[str, scene.Body]
) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Split the task's keypoints into fixed points and object centroids (keypoint -> object)."""
    fixed: dict[str, np.ndarray] = {}
    tracked: dict[str, str] = {}
    for name, spec in task.keypoints.items():
        if spec.object is not None:
            if spec.object not in bodies:
                raise ConfigError(
                    f"keypoint {name!r} tracks unknown object {spec.object!r}; "
                    f"scene objects: {choices(bodies)}"
                )
            tracked[name] = spec.object
        elif spec.position is not None:
            fixed[name] = scene.vector(spec.position, 3, f"keypoint {name!r} position")
        else:
            raise ConfigError(f"keypoint {name!r} has neither an object nor a position")
    return fixed, tracked

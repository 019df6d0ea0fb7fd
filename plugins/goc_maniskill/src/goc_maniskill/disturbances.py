"""Disturbances of the ManiSkill world, each logged as an event.

- ``knock_out`` (``agent``: index or name, default the first closed gripper holding a body;
  ``displacement``: ``[dx, dy]`` [m] from the gripper, default 0.15 m sideways): the held
  body lands on the table beside the gripper, which stays closed and empty.
- ``push`` (``object``; ``velocity``: ``[vx, vy, vz]`` [m/s]): the body gets that velocity.
- ``move_object`` (``object``; ``position`` ``[x, y, z]`` or ``delta`` ``[dx, dy, dz]`` [m]).
- ``move_goal`` (``keypoint``: a fixed keypoint; ``position`` or ``delta`` [m]): the goal
  moves (the env's marker and success check follow in our task scenes).
- ``relocate`` (``object``, default one untouched body drawn at random; ``region``,
  ``min_shift``, ``clearance``: see :mod:`goc_framework.worlds.relocation`): the body is put down
  at a random spot drawn from the episode seed.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import torch

from goc_framework.errors import ConfigError, choices
from goc_framework.interfaces.world import agent_index, check_disturbance
from goc_framework.model.scene import vector
from goc_framework.worlds import relocation
from goc_maniskill.binding import HOLD_RADIUS, Binding
from goc_maniskill.kinematics import PandaArm

if TYPE_CHECKING:
    from goc_framework.model.graph import TaskGraph

DISTURBANCES: dict[str, tuple[str, ...]] = {
    "knock_out": ("agent", "displacement"),
    "push": ("object", "velocity"),
    "move_object": ("object", "position", "delta"),
    "move_goal": ("keypoint", "position", "delta"),
    "relocate": relocation.PARAMETERS,
}
"""Disturbance kind -> its parameters."""
KNOCK_DISTANCE = 0.15
"""Default distance a knocked-out body lands from its gripper [m]."""


class DisturbedWorld(Protocol):
    """What a disturbance reads and moves of the world (the ManiSkill world provides it)."""

    @property
    def env(self) -> Any:
        """The ManiSkill env (read-only on the world)."""
        ...

    binding: Binding
    arms: list[PandaArm]
    closed: np.ndarray
    start: dict[str, np.ndarray]
    draws: relocation.Draws

    def _qpos(self) -> np.ndarray: ...


def apply(
    world: DisturbedWorld, task: TaskGraph, kind: str, params: dict[str, Any]
) -> dict[str, Any]:
    """Apply disturbance ``kind`` with ``params``; return the event record.

    Raises:
        ConfigError: Unknown kind, parameter, agent, object or keypoint, or a bad value.
    """
    check_disturbance(kind, params, DISTURBANCES)
    if kind == "knock_out":
        return _knock_out(world, task, params.get("agent"), params.get("displacement"))
    if kind == "relocate":
        return _relocate(world, task, params)
    if kind == "move_goal":
        return _move_goal(
            world, params.get("keypoint"), params.get("position"), params.get("delta")
        )
    name = params.get("object")
    objects = world.binding.objects
    if name not in objects:
        raise ConfigError(f"{kind}: unknown object {name!r}; valid: {choices(objects)}")
    actor = objects[name]
    if kind == "push":
        vel = vector(params.get("velocity"), 3, "push velocity")
        actor.set_linear_velocity(torch.tensor(vel[None], dtype=torch.float32))
        return _event(True, None, name, actor)
    centre = _new_position(np.asarray(actor.pose.p[0].cpu(), float), params, "move_object")
    _teleport(actor, centre)
    return _event(True, None, name, actor)


def _new_position(current: np.ndarray, params: dict[str, Any], what: str) -> np.ndarray:
    position, delta = params.get("position"), params.get("delta")
    if (position is None) == (delta is None):
        raise ConfigError(f"{what} needs exactly one of 'position' or 'delta'")
    if position is not None:
        return vector(position, 3, f"{what} position")
    return current + vector(delta, 3, f"{what} delta")


def _teleport(actor: Any, centre: np.ndarray) -> None:
    p = torch.tensor(np.asarray(centre, float)[None], dtype=torch.float32)
    actor.set_pose(type(actor.pose).create_from_pq(p=p, q=actor.pose.q))
    actor.set_linear_velocity(torch.zeros((1, 3)))
    actor.set_angular_velocity(torch.zeros((1, 3)))


def _event(applied: bool, agent: str | None, name: str, actor: Any) -> dict[str, Any]:
    pos = np.asarray(actor.pose.p[0].cpu(), float).tolist() if actor is not None else []
    return {"applied": applied, "agent": agent, "object": name, "position": pos}


def _held_body(points: dict[str, list[np.ndarray]], tcp: np.ndarray) -> str | None:
    """The body a closed gripper at ``tcp`` holds (``None`` for none).

    That is the body whose centre or handle (``points``, of ``Binding.grasp_points``) lies
    nearest ``tcp``, within :data:`HOLD_RADIUS`.
    """
    near = [(min(float(np.linalg.norm(p - tcp)) for p in pts), n) for n, pts in points.items()]
    near = [(d, n) for d, n in near if d < HOLD_RADIUS]
    return min(near)[1] if near else None


def _relocate(world: DisturbedWorld, task: TaskGraph, params: dict[str, Any]) -> dict[str, Any]:
    poses = world.binding.poses()
    centres = {n: centre for n, (centre, _) in poses.items()}
    states = [arm.state(q) for arm, q in zip(world.arms, world._qpos(), strict=True)]
    held = Binding.held(world.binding.grasp_points(poses), states, world.closed)
    keep = list(world.binding.fixed.values())
    drawn = relocation.choose(world.draws, params, centres, world.start, held, task.agents, keep)
    if drawn is None:
        return _event(False, None, "", None)
    name, xy = drawn
    actor = world.binding.objects[name]
    _teleport(actor, np.array([*xy, centres[name][2] + 0.002]))
    return _event(True, None, name, actor)


def _knock_out(
    world: DisturbedWorld, task: TaskGraph, agent: Any, displacement: Any
) -> dict[str, Any]:
    states = [arm.state(q) for arm, q in zip(world.arms, world._qpos(), strict=True)]
    points = world.binding.grasp_points(world.binding.poses())
    candidates = [int(agent_j) for agent_j in np.flatnonzero(world.closed)]
    order = [agent_index(task, agent)] if agent is not None else candidates
    for j in order:
        tcp = states[j].tcp
        name = _held_body(points, tcp)
        if name is None:
            continue
        actor = world.binding.objects[name]
        if displacement is None:
            base = np.asarray(
                task.agents[j].base if task.agents[j].base is not None else [0, 0, 0], float
            )
            toward = -base[:2] / max(float(np.linalg.norm(base[:2])), 1e-9)
            shift = KNOCK_DISTANCE * np.array([-toward[1], toward[0]])
        else:
            shift = vector(displacement, 2, "displacement")
        half = _half_height(world, name)
        _teleport(actor, np.array([*(tcp[:2] + shift), half + 0.002]))
        return _event(True, task.agents[j].name, name, actor)
    return _event(False, None, "", None)


def _half_height(world: DisturbedWorld, name: str) -> float:
    specs = getattr(world.env, "specs", [])
    for s in specs:
        if s.name == name:
            return float(s.half[2])
    return 0.02


def _move_goal(world: DisturbedWorld, keypoint: Any, position: Any, delta: Any) -> dict[str, Any]:
    fixed = world.binding.fixed
    if keypoint not in fixed:
        raise ConfigError(
            f"move_goal: unknown fixed keypoint {keypoint!r}; valid: {choices(fixed)}"
        )
    current = world.binding.positions(world.env)[keypoint]
    new = _new_position(current, {"position": position, "delta": delta}, "move_goal")
    if hasattr(world.env, "set_fixed"):
        world.env.set_fixed(keypoint, new)
    fixed[keypoint] = new
    return {"applied": True, "agent": None, "object": keypoint, "position": new.tolist()}

"""Keypoints bound to a ManiSkill env: ``{object: NAME}`` -> the actor named (or attributed) NAME.

A keypoint with an ``offset`` ``r_o`` is the point ``c + R r_o`` of its actor (centre ``c``,
orientation ``R``); such points are also where a gripper may take the actor (a handle).

Fixed keypoints (``{position: [x, y, z]}``) are read from the env's ``fixed`` points when it
has them (our task scenes, where a disturbance can move a goal), else from the task file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from goc_framework.errors import ConfigError, choices
from goc_framework.model.geometry import quat_to_matrix

if TYPE_CHECKING:
    from goc_framework.model.graph import TaskGraph
    from goc_maniskill.kinematics import ArmState

HELD_RADIUS = 0.03
"""A body whose centre lies this close to a closed gripper's TCP counts as held (for the
grasp orientation) [m]."""
HANDLE = "handle"
"""The kind of a grasp candidate at an offset point (see :meth:`Binding.free_bodies`)."""
HOLD_RADIUS = 0.04
"""A body this close to a closed gripper's TCP is the one it holds (may touch, knocks out)
[m]."""


def body_point(pose: Any, offset: np.ndarray) -> np.ndarray:
    """The point ``c + R r`` [m] of a body at ``pose`` (a ManiSkill ``Pose``), ``r = offset``."""
    rot = quat_to_matrix(np.asarray(pose.q[0].cpu(), float))
    return np.asarray(pose.p[0].cpu(), float) + rot @ np.asarray(offset, float)


def actor_names(env: Any) -> list[str]:
    """Names of the env's actors (what ``{object: ...}`` may name)."""
    return sorted(env.scene.actors)


def find_actor(env: Any, name: str, keypoint: str) -> Any:
    """The actor called ``name`` (by scene name, then by env attribute).

    Raises:
        ConfigError: No such actor; the message lists the env's actors.
    """
    if name in env.scene.actors:
        return env.scene.actors[name]
    attr = getattr(env, name, None)
    if attr is not None and hasattr(attr, "pose") and hasattr(attr, "set_pose"):
        return attr
    raise ConfigError(
        f"keypoint {keypoint!r} binds unknown actor {name!r} of {type(env).__name__}; "
        f"valid: {choices(actor_names(env))}"
    )


def yaw_of(quat: np.ndarray) -> float:
    """Rotation about ``z`` [rad] of a quaternion ``(w, x, y, z)``."""
    w, x, y, z = (float(v) for v in quat)
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


@dataclass
class Binding:
    """The task's keypoints resolved against one env.

    Attributes:
        actors: Keypoint name -> actor.
        fixed: Keypoint name -> fixed position from the task file [m].
        objects: Object name -> actor (the bodies keypoints track).
        dynamic: The objects that move (not kinematic markers such as a goal region).
        offsets: Keypoint name -> ``(object, r_o)`` of the keypoints with an ``offset`` [m].
    """

    actors: dict[str, Any]
    fixed: dict[str, np.ndarray]
    objects: dict[str, Any]
    dynamic: frozenset[str] = frozenset()
    offsets: dict[str, tuple[str, np.ndarray]] = field(default_factory=dict)

    def positions(self, env: Any) -> dict[str, np.ndarray]:
        """Keypoint name -> current position [m]."""
        live = getattr(env, "fixed", {})
        out = {k: np.asarray(live.get(k, p), float).copy() for k, p in self.fixed.items()}
        for k, actor in self.actors.items():
            if k in self.offsets:
                out[k] = body_point(actor.pose, self.offsets[k][1])
            else:
                out[k] = np.asarray(actor.pose.p[0].cpu(), float)
        return out

    def grasp_points(
        self, poses: dict[str, tuple[np.ndarray, float]]
    ) -> dict[str, list[np.ndarray]]:
        """Object name -> where a gripper may hold it [m]: its centre, then its offset points.

        ``poses`` from :meth:`poses`.
        """
        out = {name: [centre] for name, (centre, _) in poses.items()}
        for k, (name, r) in self.offsets.items():
            if name in out:
                out[name].append(body_point(self.actors[k].pose, r))
        return out

    def poses(self) -> dict[str, tuple[np.ndarray, float]]:
        """Object name -> (centre [m], yaw [rad])."""
        out = {}
        for name, actor in self.objects.items():
            pose = actor.pose
            out[name] = (np.asarray(pose.p[0].cpu(), float), yaw_of(np.asarray(pose.q[0].cpu())))
        return out

    @staticmethod
    def held(
        points: dict[str, list[np.ndarray]], states: list[ArmState], closed: np.ndarray
    ) -> set[str]:
        """Objects with a grasp point (of :meth:`grasp_points`) near a closed gripper."""
        tcps = [s.tcp for j, s in enumerate(states) if closed[j]]
        return {
            name
            for name, pts in points.items()
            if any(np.linalg.norm(p - tcp) < HELD_RADIUS for p in pts for tcp in tcps)
        }

    @staticmethod
    def free_bodies(
        poses: dict[str, tuple[np.ndarray, float]],
        exclude: set[str],
        kinds: dict[str, str],
        points: dict[str, list[np.ndarray]] | None = None,
    ) -> dict[str, tuple[np.ndarray, float, str]]:
        """Grasp candidates of the bodies nobody holds: name -> (``x, y`` [m], yaw [rad], kind).

        Each body is one candidate at its centre with its yaw and ``scene.objects`` kind
        (default ``cube``); each of its offset points (``points`` from :meth:`grasp_points`,
        after the centre) is another, ``NAME@i`` of kind :data:`HANDLE`, whose "yaw" is the
        direction from the centre to the point.
        """
        out: dict[str, tuple[np.ndarray, float, str]] = {}
        for n, (c, yaw) in poses.items():
            if n in exclude:
                continue
            out[n] = (c[:2], yaw, kinds.get(n, "cube"))
            for i, p in enumerate((points or {}).get(n, [])[1:]):
                d = p[:2] - c[:2]
                out[f"{n}@{i}"] = (p[:2], float(np.arctan2(d[1], d[0])), HANDLE)
        return out


def bind(env: Any, task: TaskGraph) -> Binding:
    """Resolve every keypoint of ``task`` against ``env``.

    Raises:
        ConfigError: A keypoint names an actor the env does not have, or has neither an
            object nor a position.
    """
    actors: dict[str, Any] = {}
    fixed: dict[str, np.ndarray] = {}
    objects: dict[str, Any] = {}
    offsets: dict[str, tuple[str, np.ndarray]] = {}
    for name, spec in task.keypoints.items():
        if spec.object is not None:
            actors[name] = find_actor(env, spec.object, name)
            objects[spec.object] = actors[name]
            if spec.offset is not None:
                offsets[name] = (spec.object, np.asarray(spec.offset, float).copy())
        elif spec.position is not None:
            fixed[name] = np.asarray(spec.position, float)
        else:
            raise ConfigError(f"keypoint {name!r} has neither an object nor a position")
    dynamic = frozenset(
        n for n, a in objects.items() if getattr(a, "px_body_type", "dynamic") == "dynamic"
    )
    return Binding(actors, fixed, objects, dynamic, offsets)


def arm_agents(env: Any) -> list[Any]:
    """The env's robot agents in order (one for a single-robot env)."""
    return list(env.agent.agents) if hasattr(env.agent, "agents") else [env.agent]

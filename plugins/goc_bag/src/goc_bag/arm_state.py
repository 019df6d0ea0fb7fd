"""Each agent's state at a stamp, from what a bag holds about its arm.

Three ways, per agent:

- the project's own joints ``{agent}/x, /y, /z, /theta`` (and ``{agent}/gripper`` > 0.5
  closed) on ``joint_states``, else its ``{agent}/tool`` frame on ``tf`` with the
  project's tool convention (``theta = atan2(R_21, R_11)``): an agent without an
  :class:`~goc_bag.arms.ArmSpec`;
- ``source: tf``: the spec's tool frame looked up on tf (chains of any depth) in the world
  frame, ``theta`` by the spec's convention;
- ``source: joints``: the arm's joint positions at the stamp through the URDF's forward
  kinematics, placed at the base frame's pose on tf (the world frame itself when it is).

With a spec, the gripper reads closed when its finger joints' mean position is below the
spec's ``closed_below``. Velocities: the project's joints carry theirs; otherwise ``NaN``
(the reader differentiates).

The source is anything with a bag's ``agents``, ``joints``, ``tf``, ``topics`` and ``path``
(:class:`ArmSource`): a :class:`~goc_bag.reader.Bag`, or a live cell's messages as they
arrive (``goc_ros2``), which calls :meth:`ArmReader.forget` when what is known changes.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from goc_bag.arms import ArmModel, ArmSpec, tool_state
from goc_framework.errors import ConfigError, GocError, choices

if TYPE_CHECKING:
    from goc_bag.series import JointSeries
    from goc_bag.tfbuffer import TfBuffer
    from goc_bag.topics import Topics

log = logging.getLogger(__name__)

AXES = ("x", "y", "z", "theta")
State = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]
"""``(q (M, 4), qd (M, 4) with NaN where not recorded, closed (M,), R_WT (M, 3, 3) or None)``."""


class ArmSource(Protocol):
    """What an :class:`ArmReader` reads: a bag's, or a live cell's, messages so far.

    Read-only members (plain attributes of a :class:`~goc_bag.reader.Bag` or a cell's
    observer satisfy them).
    """

    @property
    def agents(self) -> Sequence[str]:
        """Agent names, in the planner's order."""
        ...

    @property
    def joints(self) -> JointSeries:
        """The joint states."""
        ...

    @property
    def tf(self) -> TfBuffer:
        """The transforms."""
        ...

    @property
    def topics(self) -> Topics:
        """Topic names and frame ids."""
        ...

    @property
    def path(self) -> Path | str:
        """What the messages come from, for messages (a bag's path, a cell's name)."""
        ...


class ArmReader:
    """The agents' states of one bag (see the module docstring).

    Args:
        bag: The bag, its first pass read (its ``tf`` and ``joints``), or any
            :class:`ArmSource`.
        specs: Agent -> spec; agents without one are read the project's way.

    Raises:
        ConfigError: A spec for an agent the task does not have.
        GocError: An agent of which the bag holds nothing to read its state from.
    """

    def __init__(self, bag: ArmSource, specs: Mapping[str, ArmSpec]) -> None:
        unknown = sorted(set(specs) - set(bag.agents))
        if unknown:
            raise ConfigError(
                f"replay.arms: agent(s) {unknown} not in the task; valid: {choices(bag.agents)}"
            )
        self.bag, self.specs = bag, dict(specs)
        self.models = {a: ArmModel(s) for a, s in self.specs.items() if s.source == "joints"}
        self._cache: dict[int, State | str] = {}
        self.closed_ever = np.zeros(len(bag.agents), bool)
        self.q_low = np.full((len(bag.agents), 4), np.inf)
        self.q_high = np.full((len(bag.agents), 4), -np.inf)
        for agent in bag.agents:
            self._check_present(agent)

    def _check_present(self, agent: str) -> None:
        """Raise a GocError when the bag has no source of ``agent``'s state at all."""
        bag, spec = self.bag, self.specs.get(agent)
        joints = set(bag.joints.names())
        if spec is None:
            own = {f"{agent}/{a}" for a in AXES} <= joints
            if not own and bag.topics.tool(agent) not in bag.tf.parents:
                raise GocError(
                    f"{bag.path}: agent {agent!r} has neither joints {agent}/x.. on "
                    f"{bag.topics.joint_states} nor a tool frame {bag.topics.tool(agent)!r} on "
                    f"{bag.topics.tf}; joints: {choices(joints) if joints else 'none'}"
                    " (a real robot's arm: give replay.arm / replay.arms)"
                )
        elif spec.source == "joints":
            model = self.models[agent]
            missing = sorted(set(model.bag_joints) - joints)
            if missing:
                raise GocError(
                    f"{bag.path}: agent {agent!r}: arm joint(s) {missing} not on "
                    f"{bag.topics.joint_states}; joints there: "
                    f"{choices(joints) if joints else 'none'} (replay.arms.{agent}.prefix / joints)"
                )
        elif spec.tool_frame not in bag.tf.parents:
            raise GocError(
                f"{bag.path}: agent {agent!r}: tool frame {spec.tool_frame!r} not on "
                f"{bag.topics.tf}; frames: {choices(bag.tf.frames()) or 'none'}"
            )

    def forget(self) -> None:
        """Drop the states computed so far (a live source's messages change what is known)."""
        self._cache.clear()

    def problem(self, stamp: int) -> str | None:
        """Why the state at ``stamp`` [ns] is not known (``None``: it is)."""
        got = self._state(stamp)
        return got if isinstance(got, str) else None

    def state(self, stamp: int) -> State:
        """The agents' state at ``stamp`` [ns] (see the module docstring).

        Raises:
            GocError: It is not known there.
        """
        got = self._state(stamp)
        if isinstance(got, str):
            raise GocError(got)
        q, _, closed, _ = got
        self.closed_ever |= closed
        self.q_low, self.q_high = np.minimum(self.q_low, q), np.maximum(self.q_high, q)
        return got

    def _state(self, stamp: int) -> State | str:
        if stamp not in self._cache:
            try:
                self._cache[stamp] = self._compute(stamp)
            except GocError as exc:
                self._cache[stamp] = str(exc)
        return self._cache[stamp]

    def _compute(self, stamp: int) -> State:
        rows = [self._agent(a, stamp) for a in self.bag.agents]
        q = np.array([r[0] for r in rows], float).reshape(-1, 4)
        qd = np.array([r[1] for r in rows], float).reshape(-1, 4)
        closed = np.array([r[2] for r in rows], bool)
        rots = [r[3] for r in rows]
        rot = None if not rots or any(r is None for r in rots) else np.stack(rots)
        return q, qd, closed, rot

    def _agent(self, agent: str, stamp: int) -> tuple[np.ndarray, np.ndarray, bool, Any]:
        spec = self.specs.get(agent)
        if spec is None:
            return self._own(agent, stamp)
        bag = self.bag
        world = bag.topics.world_frame
        if spec.source == "joints":
            model = self.models[agent]
            positions = bag.joints.positions(model.bag_joints, stamp)
            missing = sorted(set(model.bag_joints) - set(positions))
            if missing:
                raise GocError(f"agent {agent!r}: no joint state of {missing} at this stamp")
            base = np.hstack([np.eye(3), np.zeros((3, 1))])
            if spec.base_frame not in (None, world):
                base = bag.tf.lookup(world, str(spec.base_frame), stamp)
            q, rot = model.state(base, positions)
        else:
            q, rot = tool_state(bag.tf.lookup(world, spec.tool_frame, stamp), spec.convention)
        return q, np.full(4, np.nan), self._gripper(spec, stamp), rot

    def _gripper(self, spec: ArmSpec, stamp: int) -> bool:
        fingers = self.bag.joints.positions(spec.gripper_joints, stamp)
        if not fingers or spec.closed_below is None:
            return False
        return float(np.mean(list(fingers.values()))) < spec.closed_below

    def _own(self, agent: str, stamp: int) -> tuple[np.ndarray, np.ndarray, bool, Any]:
        """The project's own joints, else its tool frame (see the module docstring)."""
        bag = self.bag
        names = [f"{agent}/{axis}" for axis in AXES]
        values = [bag.joints.at(n, stamp) for n in names]
        grip = bag.joints.at(f"{agent}/gripper", stamp)
        closed = grip is not None and grip[0] > 0.5
        rot = None
        if bag.topics.tool(agent) in bag.tf.parents:
            pose = bag.tf.lookup(bag.topics.world_frame, bag.topics.tool(agent), stamp)
            rot = pose[:, :3]
        if all(v is not None for v in values):
            pv = np.array(values, float)
            return pv[:, 0], pv[:, 1], closed, rot
        if rot is None:
            raise GocError(f"agent {agent!r}: no joint state or tool frame at this stamp")
        q = np.array([*pose[:, 3], np.arctan2(pose[2, 1], pose[1, 1])])
        return q, np.full(4, np.nan), closed, rot

    def warn_if_still(self) -> None:
        """Warn about an agent whose gripper never closed or whose tool never moved."""
        bag = self.bag
        for j, agent in enumerate(bag.agents):
            source = self._source(agent)
            if not np.isfinite(self.q_low[j]).all():
                continue
            if float(np.max(self.q_high[j, :3] - self.q_low[j, :3])) < 1e-3:
                log.warning(
                    "%s: agent %r: the tool never moved over the replay (read from %s)",
                    bag.path,
                    agent,
                    source,
                )
            if not self.closed_ever[j]:
                log.warning(
                    "%s: agent %r: the gripper never closed over the replay (read from %s)",
                    bag.path,
                    agent,
                    self._gripper_source(agent),
                )

    def _source(self, agent: str) -> str:
        spec, t = self.specs.get(agent), self.bag.topics
        if spec is None:
            joints = {f"{agent}/{a}" for a in AXES} <= set(self.bag.joints.names())
            return f"joints {agent}/x.. on {t.joint_states}" if joints else f"tf {t.tool(agent)}"
        if spec.source == "joints":
            return f"{t.joint_states} through {spec.urdf}"
        return f"tf {spec.tool_frame}"

    def _gripper_source(self, agent: str) -> str:
        spec = self.specs.get(agent)
        if spec is None:
            return f"joint {agent}/gripper > 0.5"
        if not spec.gripper_joints:
            return "no gripper joints (replay.arms.<agent>.gripper_joints)"
        return f"joints {list(spec.gripper_joints)} < {spec.closed_below}"


def differenced(
    qd: np.ndarray, q: np.ndarray, t: float, prev: tuple[float, np.ndarray] | None
) -> np.ndarray:
    """``qd`` with the velocities not recorded (NaN) differenced from ``prev = (t', q')``.

    ``(q - q') / (t - t')`` [per s]; zero at the first state or when ``t <= t'``.
    """
    if not np.isnan(qd).any():
        return qd
    dq = (q - prev[1]) / (t - prev[0]) if prev is not None and t > prev[0] else 0.0 * q
    return np.where(np.isnan(qd), dq, qd)

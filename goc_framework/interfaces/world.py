"""The interface between the planner and a world (kinematic, physics simulator, robot).

Configurations are ``q = (x, y, z, theta)`` per agent: gripper position [m] and tilt [rad].
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from goc_framework.errors import ConfigError, GocError, choices

if TYPE_CHECKING:
    from pathlib import Path

    from goc_framework.model.graph import TaskGraph
    from goc_framework.model.workspace import Workspace


TIGHTENING_MARGINS: tuple[str, ...] = ("plan_tol_scale",)
"""World margins a planner adopts when they are smaller than its own setting: the fraction
of a constraint's tolerance waypoints are planned with (a physical gripper needs them near
the middle of the tolerance: it shifts what it grasps by the rest)."""


@dataclass
class Observation:
    """What the planner sees at time ``t``.

    Attributes:
        t: World time [s].
        q: ``(M, 4)`` agent configurations.
        qd: ``(M, 4)`` agent velocities.
        gripper_closed: ``(M,)`` whether each gripper is closed.
        keypoints: Keypoint name -> 3-D position [m].
        keypoint_age: Keypoint name -> age of its estimate [s] (0 = observed now).
        keypoint_confidence: Keypoint name -> confidence of its estimate in ``[0, 1]``
            (a keypoint without an entry counts as 1).
        frames: Raw sensor data (camera images, ...) for perception sources.
        tool_rotations: ``(M, 3, 3)`` orientation of each gripper's tool frame in the world
            frame (a robot's forward kinematics), where the world knows it: an object held
            rigidly turns with it (planners carry an unseen held keypoint so). ``None``:
            unknown (a held keypoint then moves with its gripper's position only).
    """

    t: float
    q: np.ndarray
    qd: np.ndarray
    gripper_closed: np.ndarray
    keypoints: dict[str, np.ndarray]
    keypoint_age: dict[str, float] = field(default_factory=dict)
    keypoint_confidence: dict[str, float] = field(default_factory=dict)
    frames: dict[str, Any] = field(default_factory=dict)
    tool_rotations: np.ndarray | None = None


@dataclass
class Command:
    """What the planner sends each control period.

    Attributes:
        dt: Spacing of the trajectory samples [s].
        positions: ``(H, M, 4)`` configurations at ``t + k dt``, ``k = 1..H``.
        velocities: ``(H, M, 4)`` velocities at those instants.
        gripper_close: ``(M,)`` desired gripper state (``True`` = closed).
    """

    dt: float
    positions: np.ndarray
    velocities: np.ndarray
    gripper_close: np.ndarray


@dataclass
class Evaluation:
    """A world's own verdict on the episode, from its true state.

    Attributes:
        success: Whether the task's goal holds (objects at rest, nothing held).
        reason: Why not, when ``success`` is false.
        info: Extra measurements (e.g. per-constraint violations).
    """

    success: bool
    reason: str = ""
    info: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class TrackingLimits:
    """How far and how long an arm may be off its command before it is a fault.

    An episode judges each arm over the last ``max_time`` (see
    :mod:`goc_framework.experiments.tracking`): off its path (further than ``max_error``
    from where a command sent ``lookahead`` earlier put it, in at least ``fraction`` of the
    checks) or stalled (less than ``min_progress`` of at least ``min_travel`` of commanded
    travel made good) is a ``tracking_fault`` event.

    Attributes:
        max_error: Largest tracking error [m] that is not a fault.
        max_time: The window the error is judged over [s].
        lookahead: How far ahead of the observation the compared command was sent [s]:
            each observation is checked against the command sent ``lookahead`` earlier,
            whose samples say where the gripper should be by now (one step would not do:
            a planner that re-plans from the measured state commands little motion per
            step to an arm that stalls).
        fraction: Share of the window's checks above ``max_error`` that makes a fault.
        min_travel: Least commanded travel in the window for the stall test [m].
        min_progress: A gripper that made good less than this share of its commanded
            travel in the window has stalled.
    """

    max_error: float = 0.03
    max_time: float = 1.0
    lookahead: float = 0.4
    fraction: float = 0.5
    min_travel: float = 0.05
    min_progress: float = 0.15

    def __post_init__(self) -> None:
        for name in ("fraction", "min_progress"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0.0 < value <= 1.0):
                raise ConfigError(f"tracking {name} must be in (0, 1], got {value!r}")
        for name in ("max_error", "max_time", "lookahead", "min_travel"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise ConfigError(f"tracking {name} must be a positive number, got {value!r}")


class World(ABC):
    """A world the planner acts in.

    Attributes:
        control_dt: Time one :meth:`step` advances [s].
        goal_slack: Violation of a goal constraint its verdict accepts [m].
    """

    name: str = ""
    control_dt: float = 0.05
    goal_slack: float = 0.0
    """How far [m] its own verdict lets a goal constraint be violated (a recording keeps it,
    so a replay judges the goal as the recorded world did)."""
    disturbance_kinds: Mapping[str, tuple[str, ...]] | None = None
    """The disturbances :meth:`disturb` applies, kind -> the names of its parameters, when
    the world can tell before :meth:`reset` (``goc run`` checks a run's disturbances against
    it before the episode); ``None``: :meth:`disturb` alone refuses what it does not know."""

    @abstractmethod
    def reset(self, task: TaskGraph, seed: int) -> Observation:
        """Build the scene for ``task`` (randomised by ``seed``); return the first observation."""

    @abstractmethod
    def step(self, command: Command) -> Observation:
        """Apply ``command`` for ``control_dt`` and return the next observation."""

    @abstractmethod
    def evaluate(self) -> Evaluation:
        """Judge success from the world's true state."""

    @abstractmethod
    def disturb(self, kind: str, **params: Any) -> dict[str, Any]:
        """Apply a disturbance (``knock_out``, ``move_object``, ...); return the event record."""

    @property
    def margins(self) -> dict[str, float]:
        """Lower bounds this world's bodies put on a planner's safety margins.

        Keys name planner options (``min_distance``, ``clearance``, ``approach_height``
        [m]); a planner raises its own setting to at least the value (arms are bulkier
        than the points of the kinematic world), except for the options in
        :data:`TIGHTENING_MARGINS`, where the smaller value is the safer one and a planner
        lowers its setting to at most the value. Empty by default.
        """
        return {}

    @property
    def workspaces(self) -> dict[str, Workspace]:
        """Where each agent's gripper can get to, as this world knows it after :meth:`reset`.

        Agent name -> :class:`~goc_framework.model.workspace.Workspace`: a region every
        point of which the agent reaches in the orientation this world grasps with. The
        episode hands the planner the task with these attached to its agents
        (:func:`~goc_framework.model.graph.with_workspaces`); the task file's ``base`` /
        ``reach`` sphere still applies as well. Empty by default (nothing known).
        """
        return {}

    @property
    def tracking_limits(self) -> TrackingLimits:
        """When an arm off its command is a fault (:class:`TrackingLimits`; 3 cm for 1 s)."""
        return TrackingLimits()

    def settle(self) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Finish what the last command started (grippers opening, objects coming to rest).

        Called once when the planner is done, before :meth:`evaluate`; the agents hold
        still. A no-op by default (the kinematic world acts at once).
        """

    def note_cycle(self, record: Any) -> None:  # noqa: B027 - optional hook
        """The planner's record of the cycle whose command :meth:`step` gets next.

        ``record`` is a :class:`~goc_framework.interfaces.planner.CycleRecord` (typed
        ``Any`` here: the planner's interface imports this one).

        Its remaining nodes ``R``, assignment and events; a live cell publishes them for its
        users' tools. A no-op by default.
        """

    def review(self, events: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
        """What the world says of the episode's events, for ``metrics.json``'s ``world``.

        Called once after :meth:`evaluate` with every event of the episode (``progress``,
        ``backtrack``, ...). A recording compares them with the recorded run's; empty by
        default.
        """
        return {}

    @property
    def episode_over(self) -> bool:
        """Whether the world ended the episode itself (e.g. a simulator's step limit)."""
        return False

    @property
    def end_reason(self) -> str:
        """Why the world ended the episode, once :attr:`episode_over` (for ``metrics.json``)."""
        return "the world's step limit reached"

    def enable_video(self, directory: Path) -> None:
        """Record an mp4 of the following episodes into ``directory``.

        Raises:
            ConfigError: This world cannot record video (the default).
        """
        raise ConfigError(
            f"env {self.name!r} cannot record video; video=true needs a rendering world "
            "(env=maniskill)"
        )

    def close(self) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Release resources (renderers, files)."""


COMMAND_DOF = 4
"""Entries of one agent's configuration in a command: ``(x, y, z, theta)``."""


def check_command(command: Command, num_agents: int) -> None:
    """Refuse a command a world cannot follow, naming the field.

    A world calls it first in ``step``: ``positions`` and ``velocities`` must be
    ``(H, M, 4)`` with ``H >= 1`` and finite, ``gripper_close`` ``(M,)``, ``dt`` finite and
    ``> 0`` [s].

    Args:
        command: The planner's command.
        num_agents: ``M``, the world's agents.

    Raises:
        GocError: The first field with a wrong shape or a non-finite entry.
    """
    m = num_agents
    for name in ("positions", "velocities"):
        value = np.asarray(getattr(command, name), dtype=float)
        if value.ndim != 3 or value.shape[0] < 1 or value.shape[1:] != (m, COMMAND_DOF):
            raise GocError(
                f"command.{name} must have shape (H, {m}, {COMMAND_DOF}) with H >= 1, "
                f"got {value.shape}"
            )
        if not np.all(np.isfinite(value)):
            raise GocError(f"command.{name} has non-finite entries")
    close = np.asarray(command.gripper_close)
    if close.shape != (m,):
        raise GocError(f"command.gripper_close must have shape ({m},), got {close.shape}")
    if not (np.isfinite(command.dt) and command.dt > 0.0):
        raise GocError(f"command.dt must be a finite number > 0 [s], got {command.dt}")


def check_disturbance(
    kind: str, params: Mapping[str, Any], known: Mapping[str, tuple[str, ...]]
) -> None:
    """Validate a disturbance request against a world's ``kind -> parameters`` table.

    Raises:
        ConfigError: Unknown kind or parameter (the message lists the valid ones).
    """
    if kind not in known:
        raise ConfigError(f"unknown disturbance {kind!r}; valid: {choices(known)}")
    unknown = set(params) - set(known[kind])
    if unknown:
        raise ConfigError(
            f"disturbance {kind}: unknown parameter(s) {choices(unknown)}; "
            f"valid: {choices(known[kind])}"
        )


def agent_index(task: TaskGraph, agent: Any) -> int:
    """An agent's index from its index or its name.

    Raises:
        ConfigError: Unknown name, index out of range, or neither an index nor a name.
    """
    if isinstance(agent, str):
        if agent not in task.agent_index:
            raise ConfigError(f"unknown agent {agent!r}; valid: {choices(task.agent_index)}")
        return task.agent_index[agent]
    if isinstance(agent, bool) or not isinstance(agent, int | np.integer):
        raise ConfigError(f"agent must be an index or a name, got {agent!r}")
    if not 0 <= agent < task.num_agents:
        raise ConfigError(
            f"agent index {agent} out of range 0..{task.num_agents - 1}; "
            f"agents: {choices(task.agent_index)}"
        )
    return int(agent)

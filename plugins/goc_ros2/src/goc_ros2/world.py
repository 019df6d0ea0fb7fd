"""The live world (``env=ros2``): the planner drives a ROS 2 cell over DDS.

Task Description:
    The cell (a real one, or ``goc robot-sim``) publishes its cameras, ``/tf``,
    ``/tf_static``, ``/joint_states`` and, on sim time, ``/clock``; the planner reads them
    as a replay reads a bag (:mod:`goc_ros2.observer`: the same :mod:`goc_bag` message
    layer) and answers every observation with per-arm commands (:mod:`goc_ros2.commands`):
    a MoveIt Servo twist (``env.command: twist``), a pose target (``pose``) or both, and the
    gripper. It also publishes the plan (``/goc/plan``, a line strip per arm through the
    horizon) and the graph (``/goc/graph``, JSON: the task's nodes and edges, the
    command's time, the commanded grippers, and the planner's remaining nodes,
    assignment and events of the cycle, which :meth:`Ros2World.note_cycle` is handed).

    :meth:`Ros2World.reset` subscribes (sensor QoS for cameras and ``/clock``, reliable for
    joint states and tf, latched for ``tf_static``) and publishes nothing; it waits, at
    most ``startup_timeout`` [s], for the first complete observation (a frame set,
    :mod:`goc_ros2.observer`). Episode time is ``t = (s - s_0) 1e-9`` [s], ``s`` the
    observation's header stamp and ``s_0`` the first's (on sim time the stamps are the
    cell's ``/clock``). :meth:`Ros2World.step` publishes the command (its stamps: the
    stamp of the observation it answers, ``frame_id`` the world frame), then waits for a
    fresh observation (a frame set newer than the last used; of several, the newest, the
    others counted skipped).

    No command goes out from a stale belief: a command whose observation is older than
    ``frame_timeout`` when it would be published (on the wall clock since the observation
    completed, or on sim time since its stamp) is replaced by a stop and counted
    (``stale_commands``). The watchdog: no fresh observation within ``frame_timeout`` [s]
    (on sim time: ``frame_timeout`` of ``/clock`` past the last observation, or
    ``startup_timeout`` of wall time without one) publishes a stop to every arm (zero
    twist, the present pose, grippers as last commanded), ends the episode
    (:attr:`Ros2World.episode_over`) and publishes nothing after that. :meth:`Ros2World.
    close` (``goc run`` calls it also after an exception or Ctrl-C) stops the arms unless
    the last thing they were sent was a stop.

Randomizations:
    None: the cell is what it is (the seed is ignored).

Success Conditions:
    - the cell's verdict, where it publishes one (``std_msgs/String`` JSON ``{"success":
      bool, "reason": str}`` on :data:`goc_ros2.link.VERDICT`): its newest, awaited for
      ``frame_timeout`` after the arms stopped; ``judged_on: cell``;
    - else, where the cell publishes true keypoints (a simulated cell's ``/goc/keypoints``):
      every goal constraint on the last ones within ``goal_tol``; ``judged_on: truth``;
    - else the planner's completion of the graph on the estimates (``run_episode``
      decides); ``judged_on: graph``.

    A watchdog stop fails the episode (``watchdog: no fresh observation within X s since
    t=...``). :meth:`Ros2World.evaluate`'s ``info`` (``metrics.json``'s ``world``) has the
    observation-to-command latency [s] (``latency_s``: p50, p99, max, from the receive
    time of the message that completed an observation to the publication of the command
    answering it), frames received, used and skipped, messages lost, stale commands, the
    watchdog events and per-camera counts.
"""

from __future__ import annotations

import copy
import json
import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np
from goc_bag import messages as msg
from goc_bag.arms import ArmSpec, arm_specs
from goc_bag.decisions import decisions
from goc_bag.world import goal_verdict

from goc_framework.errors import ConfigError, GocError
from goc_framework.experiments.graph_figure import graph_record
from goc_framework.interfaces.options import choice_param, flag_param, mapping_param, real_param
from goc_framework.interfaces.planner import CycleRecord
from goc_framework.interfaces.world import (
    Command,
    Evaluation,
    Observation,
    World,
    check_command,
)
from goc_ros2 import commands as cmd
from goc_ros2.dds import Bus, check_domain_id
from goc_ros2.link import CellLink
from goc_ros2.observer import COMPRESSED, FrameSet, Observer, Snapshot
from goc_ros2.session_bag import SessionBag
from goc_ros2.topics import BOOL, MARKERS, POSE, STRING, TWIST, CellTopics
from goc_ros2.world_options import COMMANDS, cameras_param, sim_time_param

if TYPE_CHECKING:
    from goc_framework.model.graph import TaskGraph

log = logging.getLogger(__name__)

DISCOVERY_POLL = 0.1
"""How often start-up looks for cameras on the discovery data [s] (``env.cameras: null``)."""


@dataclass
class Stats:
    """What a session counts (:meth:`Ros2World.evaluate`'s ``info``).

    Attributes:
        used: Observations built.
        skipped: Frame sets never used (a newer one was).
        latencies: Observation-to-command latencies [s].
        stale: Commands replaced by a stop (their observation was too old).
        published: Arm commands published (one per arm and cycle; stops included).
        watchdog: The watchdog's events.
    """

    used: int = 0
    skipped: int = 0
    latencies: list[float] = field(default_factory=list)
    stale: int = 0
    published: int = 0
    watchdog: list[dict[str, Any]] = field(default_factory=list)

    def latency(self) -> dict[str, float | int | None]:
        """``{p50, p99, max, n}`` of the latencies [s] (``None`` without any)."""
        if not self.latencies:
            return {"p50": None, "p99": None, "max": None, "n": 0}
        a = np.asarray(self.latencies)
        p50, p99 = np.percentile(a, [50, 99])
        return {"p50": float(p50), "p99": float(p99), "max": float(a.max()), "n": int(a.size)}


class Ros2World(World):
    """A live ROS 2 cell as a world (see the module docstring).

    Args:
        domain_id: The DDS domain (``ROS_DOMAIN_ID``), 0..232.
        loopback: This machine only (:class:`goc_ros2.dds.Bus`).
        profile: Sensor topic layout (:data:`goc_bag.topics.PROFILES`) under ``topics``.
        topics: Topic names over the profile's
            (:meth:`goc_ros2.topics.CellTopics.from_config` keys; ``None`` values: the
            profile's).
        cameras: The cameras (names in the topic templates); ``None`` or ``True``: every
            camera found publishing on the colour template by the first observation;
            ``False``: none.
        arm: How every agent's arm is read (:meth:`goc_bag.arms.ArmSpec.from_config`, a
            template in ``{agent}``); ``None``: the project's own joints or tool frames.
        arms: Agent -> its arm's keys over ``arm``.
        command: ``twist``, ``pose`` or ``both``.
        control_dt: The cell's frame period [s].
        frame_timeout: The watchdog [s] (see the module docstring).
        settle_time: How long the arms are held still for the cell to finish once the
            planner is done [s of the cell's time] (:meth:`settle`).
        startup_timeout: The longest wait for the first observation [s].
        slop: Largest header-stamp difference of a colour and a depth frame that pair, and
            how far past their samples joint states and transforms are read [s].
        sim_time: ``auto`` (follow ``/clock`` when it is published), ``true`` or ``false``.
        objects: Object name -> ``{id, half}`` (segmentation ids, half extents [m]).
        margins: The cell's planner margins (``{min_distance: 0.1, ...}`` [m]).
        record: A rosbag2 directory to record the session into (``None``: none).
        goal_tol: Tolerance of the goal on a simulated cell's true keypoints [m]
            (``None``: 0).
        tool_rotations: Whether observations give the tools' orientations (``None``: when
            every agent's arm is read through ``arm``/``arms``).

    Raises:
        ConfigError: A bad value (naming its key), profile, topic key or arm mapping.
    """

    name = "ros2"
    disturbance_kinds: Mapping[str, tuple[str, ...]] = MappingProxyType({})
    """None: a live cell is disturbed by hand (``goc run`` refuses any before the episode)."""

    def __init__(
        self,
        domain_id: int = 0,
        loopback: bool = False,
        profile: str = "realsense",
        topics: dict[str, Any] | None = None,
        cameras: Any = None,
        arm: dict[str, Any] | None = None,
        arms: dict[str, Any] | None = None,
        command: str = "twist",
        control_dt: float = 0.05,
        frame_timeout: float = 1.0,
        settle_time: float = 1.0,
        startup_timeout: float = 30.0,
        slop: float = 0.015,
        sim_time: Any = "auto",
        objects: dict[str, Any] | None = None,
        margins: dict[str, Any] | None = None,
        record: str | None = None,
        goal_tol: float | None = None,
        tool_rotations: bool | None = None,
    ) -> None:
        self.domain_id = check_domain_id(domain_id)
        self.loopback = flag_param("loopback", loopback)
        self.topics = CellTopics.from_config(mapping_param("topics", topics), str(profile))
        self.cameras = cameras_param(cameras)
        self.arm, self.arms = mapping_param("arm", arm), mapping_param("arms", arms)
        self.command = choice_param("command", command, COMMANDS)
        self.control_dt = real_param("control_dt", control_dt, low=0.0, strict=True)
        self.frame_timeout = real_param("frame_timeout", frame_timeout, low=0.0, strict=True)
        self.settle_time = real_param("settle_time", settle_time, low=0.0, high=60.0)
        self.startup_timeout = real_param("startup_timeout", startup_timeout, low=0.0, strict=True)
        self.slop = real_param("slop", slop, low=0.0, high=1.0)
        self.sim_time = sim_time_param(sim_time)
        self.objects = mapping_param("objects", objects)
        self.given_margins = {
            str(k): real_param(f"margins.{k}", v, finite=False)
            for k, v in mapping_param("margins", margins).items()
        }
        self.record = None if record in (None, "") else Path(str(record))
        self.goal_tol = None if goal_tol is None else real_param("goal_tol", goal_tol, low=0.0)
        self.goal_slack = self.goal_tol or 0.0
        self.tool_rotations = (
            None if tool_rotations is None else flag_param("tool_rotations", tool_rotations)
        )
        self.link: CellLink | None = None
        self._task: TaskGraph | None = None
        self._clear()

    def _clear(self) -> None:
        """Forget the session's state (a new :meth:`reset`)."""
        self.stats = Stats()
        self.snap: Snapshot | None = None
        self.last_obs: Observation | None = None
        self.stamp0 = 0
        self.over_reason = ""
        self.stopped = True
        self.gripper: np.ndarray | None = None
        self.specs: dict[str, ArmSpec] = {}
        self.structure: dict[str, Any] = {}
        self.cycle: CycleRecord | None = None
        self.cycles = 0
        self.recorder: SessionBag | None = None

    # -- start-up ---------------------------------------------------------------------------
    def reset(self, task: TaskGraph, seed: int) -> Observation:
        """Join the cell and return its first complete observation (``seed`` is ignored).

        Raises:
            ConfigError: ``arms`` names an agent the task does not have, a bad arm mapping,
                or ``record`` exists.
            GocError: No complete observation within ``startup_timeout`` (the message names
                the topics nothing arrived on and the frames or joints that were missing),
                or the DDS domain cannot be joined.
        """
        self.close()
        self._clear()
        names = [a.name for a in task.agents]
        self._task, self.specs = task, self._specs(names)
        observer = Observer(
            self.topics.sensors,
            names,
            self.specs,
            self.cameras or (),
            slop=self.slop,
            window=self.control_dt,
            objects=self.objects,
            tool_rotations=self.tool_rotations,
            name=f"env=ros2 (DDS domain {self.domain_id})",
        )
        self.recorder = SessionBag(self.record, self.topics.sensors.scene) if self.record else None
        try:
            bus = Bus(self.domain_id, self.loopback)
            self.link = CellLink(bus, self.topics, observer, self.recorder)
            self._make_publishers(names)
            self.structure = {k: v for k, v in graph_record(task, []).items() if k != "final"}
            self.cycle, self.cycles = None, 0
            first = self._startup()
        except BaseException:
            self.close()
            raise
        return first

    def _specs(self, agents: list[str]) -> dict[str, ArmSpec]:
        """Each agent's :class:`~goc_bag.arms.ArmSpec` (:func:`goc_bag.arms.arm_specs`)."""
        return arm_specs(agents, self.arm, self.arms, "env")

    def _make_publishers(self, agents: list[str]) -> None:
        """Create every publisher now, so that the cell has matched them by the first command."""
        link, c = self._link(), self.topics.commands
        for agent in agents:
            if self.command in ("twist", "both"):
                link.publisher(c.of("twist", agent), TWIST)
            if self.command in ("pose", "both"):
                link.publisher(c.of("pose", agent), POSE)
            link.publisher(c.of("gripper", agent), BOOL)
        link.publisher(c.plan, MARKERS)
        link.publisher(c.graph, STRING)

    def _link(self) -> CellLink:
        if self.link is None:
            raise GocError("env=ros2: reset(task, seed) first")
        return self.link

    def _startup(self) -> Observation:
        """Wait for the first complete observation (see :meth:`reset`)."""
        link = self._link()
        deadline = time.monotonic() + self.startup_timeout
        discovering = self.cameras is None
        while True:
            link.drain()
            if discovering:
                link.discover_cameras()
            found = self._first_set(discovering)
            if found is not None:
                break
            left = deadline - time.monotonic()
            if left <= 0:
                raise GocError(self._startup_failure())
            link.wait(min(left, DISCOVERY_POLL) if discovering else left)
        link.stop_discovery()
        self.stamp0 = found.stamp
        log.info(
            "env=ros2: first observation at stamp %d (cameras: %s; %s)",
            found.stamp,
            ", ".join(sorted(link.observer.cameras)) or "none",
            "sim time" if self.on_sim_time else "wall clock",
        )
        return self._use(found)

    def _first_set(self, discovering: bool) -> FrameSet | None:
        """The newest complete frame set, once what start-up needs has arrived."""
        link = self._link()
        if discovering and not link.observer.cameras:
            return None
        if self.sim_time == "true" and link.clock_ns is None:
            return None
        return link.observer.newest(None)

    def _startup_failure(self) -> str:
        """The start-up timeout's message: what never arrived."""
        link = self._link()
        sensors = self.topics.sensors
        parts = []
        if self.cameras is None and not link.observer.cameras:
            parts.append(
                f"no camera publishes on {sensors.color} (or {sensors.color}{COMPRESSED['color']})"
                " (env.cameras lists them; false: none)"
            )
        if self.sim_time == "true" and link.clock_ns is None:
            parts.append(f"no message on {self.topics.clock} (env.sim_time=true)")
        parts.append(link.observer.missing())
        return (
            f"env=ros2: no complete observation within {self.startup_timeout:g} s "
            f"(env.startup_timeout) on DDS domain {self.domain_id}"
            f"{' (loopback)' if self.loopback else ''}: " + "; ".join(parts)
        )

    # -- observations -----------------------------------------------------------------------
    def _use(self, found: FrameSet) -> Observation:
        """The observation of a complete frame set (counted used, its older ones skipped)."""
        snap = self._link().observer.build(found)
        self.stats.used += 1
        self.stats.skipped += found.skipped
        self.snap = snap
        task = self._task
        assert task is not None
        fixed = {k: s.position for k, s in task.keypoints.items() if s.position is not None}
        kps = {k: np.asarray(p, float) for k, p in fixed.items()} | snap.keypoints
        rotations = snap.rotations if self._link().observer.rotations else None
        obs = Observation(
            t=(snap.stamp - self.stamp0) * 1e-9,
            q=snap.q.copy(),
            qd=snap.qd.copy(),
            gripper_closed=snap.closed.copy(),
            keypoints=kps,
            keypoint_age=dict.fromkeys(kps, 0.0),
            frames=snap.frames,
            tool_rotations=None if rotations is None else rotations.copy(),
        )
        self.last_obs = obs
        return obs

    # -- commands ---------------------------------------------------------------------------
    def note_cycle(self, record: CycleRecord) -> None:
        """Keep the planner's record of the cycle for ``/goc/graph`` (its ``R``, assignment).

        With ``record``, a cycle with events also goes into the session's bag as a decision
        (``/goc/decisions``, :func:`goc_bag.decisions.decisions`' rows), so a replay of it
        compares its own with the live run's.
        """
        self.cycle = record
        self.cycles += 1
        if self.recorder is not None and record.events:
            (row,) = decisions([record])
            row["cycle"] = self.cycles - 1
            topic = self.topics.sensors.decisions
            self.recorder.write(topic, msg.string(json.dumps(row)), time.monotonic_ns())

    def step(self, command: Command) -> Observation:
        """Publish ``command`` (answering the last observation) and return the next fresh one.

        After the watchdog (:attr:`episode_over`) nothing is published and the last
        observation is returned again.

        Raises:
            GocError: Called before :meth:`reset`, a command of the wrong shape (naming the
                field), or a message from the cell that cannot be used (naming its topic).
        """
        self._link()
        assert self._task is not None
        check_command(command, self._task.num_agents)
        if self.over_reason:
            return self._repeat()
        if self._stale():
            self.stats.stale += 1
            log.warning("env=ros2: the planner's command answers a stale observation: stopped")
            self._stop()
        else:
            self._publish(command)
        found = self._await_fresh()
        if found is None:
            self._watchdog()
            return self._repeat()
        return self._use(found)

    @property
    def on_sim_time(self) -> bool:
        """Whether the session follows the cell's ``/clock`` (``auto``: once one arrived)."""
        if self.sim_time == "auto":
            return self.link is not None and self.link.clock_ns is not None
        return self.sim_time == "true"

    def _repeat(self) -> Observation:
        assert self.last_obs is not None
        return copy.copy(self.last_obs)

    def _age(self) -> float:
        """How old the last observation is [s]: on sim time by ``/clock``, else the wall."""
        link, snap = self._link(), self.snap
        assert snap is not None
        if self.on_sim_time and link.clock_ns is not None:
            return (link.clock_ns - snap.stamp) * 1e-9
        return (time.monotonic_ns() - snap.complete_ns) * 1e-9

    def _stale(self) -> bool:
        return self._age() > self.frame_timeout

    def _convention(self, agent: str) -> str:
        spec = self.specs.get(agent)
        return spec.convention if spec is not None else "goc"

    def _rotation(self, j: int) -> np.ndarray | None:
        snap = self.snap
        assert snap is not None
        return None if snap.rotations is None else snap.rotations[j]

    def _publish(self, command: Command) -> None:
        """Every arm's messages, the plan and the graph (see :mod:`goc_ros2.commands`)."""
        link, snap, task = self._link(), self.snap, self._task
        assert snap is not None and task is not None
        frame, stamp = self.topics.sensors.world_frame, snap.stamp
        for j, agent in enumerate(a.name for a in task.agents):
            arm = cmd.arm_command(
                command, j, snap.q[j], self._rotation(j), self._convention(agent), stamp, frame
            )
            self._send(agent, arm)
        self.stats.latencies.append((time.monotonic_ns() - snap.complete_ns) * 1e-9)
        self.gripper = np.asarray(command.gripper_close, bool).copy()
        c = self.topics.commands
        link.publish(c.plan, cmd.plan_markers(command.positions, stamp, frame))
        t = (stamp - self.stamp0) * 1e-9
        graph = cmd.graph_message(self.structure, t, stamp, self.gripper.tolist(), self.cycle)
        link.publish(c.graph, graph)
        self.stopped = False

    def _send(self, agent: str, arm: cmd.ArmCommand) -> None:
        """One arm's command: the gripper first, then the motion.

        A cell on sim time steps once every arm's stamped twist or pose answering its
        observation has come; the gripper's ``std_msgs/Bool`` has no stamp to wait for, so
        it goes out first: sent after the motion, a release could reach the cell a step late
        and the arm carried the object one step further.
        """
        link, c = self._link(), self.topics.commands
        link.publish(c.of("gripper", agent), arm.gripper)
        if self.command in ("twist", "both"):
            link.publish(c.of("twist", agent), arm.twist)
        if self.command in ("pose", "both"):
            link.publish(c.of("pose", agent), arm.pose)
        self.stats.published += 1

    def _stop(self) -> None:
        """A stop to every arm: zero twist, the present pose, grippers as last commanded."""
        snap, task = self.snap, self._task
        if snap is None or task is None or self.link is None:
            return
        close = self.gripper if self.gripper is not None else snap.closed
        frame = self.topics.sensors.world_frame
        for j, agent in enumerate(a.name for a in task.agents):
            arm = cmd.stop_command(
                snap.q[j],
                self._rotation(j),
                self._convention(agent),
                bool(close[j]),
                snap.stamp,
                frame,
            )
            self._send(agent, arm)
        self.stopped = True

    def _await_fresh(self) -> FrameSet | None:
        """The newest frame set newer than the last used, or ``None`` (the watchdog)."""
        link, snap = self._link(), self.snap
        assert snap is not None
        wall_limit = self.startup_timeout if self.on_sim_time else self.frame_timeout
        deadline = time.monotonic() + wall_limit
        while True:
            link.drain()
            found = link.observer.newest(snap.stamp)
            if found is not None:
                return found
            left = deadline - time.monotonic()
            if left <= 0 or (self.on_sim_time and self._age() > self.frame_timeout):
                return None
            link.wait(left)

    def _watchdog(self) -> None:
        """Stop every arm and end the episode (see the module docstring)."""
        assert self.last_obs is not None
        since = float(self.last_obs.t)
        clock = "of /clock" if self.on_sim_time else ""
        waited = f"{self.frame_timeout:g} s{' ' + clock if clock else ''}"
        self.over_reason = f"watchdog: no fresh observation within {waited} since t={since:.3f} s"
        self._stop()
        self.stats.watchdog.append(
            {"t": since, "frame_timeout_s": self.frame_timeout, "sim_time": self.on_sim_time}
        )
        log.error("env=ros2: %s; every arm stopped, the episode ends", self.over_reason)

    def settle(self) -> None:
        """The planner is done: hold every arm still while the cell finishes what it began.

        Every fresh observation for up to ``settle_time`` [s] of the cell's time is answered
        with a stop (zero twist, the present pose, grippers as last commanded), so a cell on
        sim time goes on stepping and a gripper finishes opening, as a world's own
        :meth:`~goc_framework.interfaces.world.World.settle` does in one process; it ends
        early once the cell's verdict says success, or when the cell stops answering.
        """
        if self.stopped or self.over_reason or self.snap is None:
            return
        self._stop()
        start = self.snap.stamp
        while (self.snap.stamp - start) * 1e-9 < self.settle_time and not self._cell_done():
            found = self._await_fresh()
            if found is None:
                return
            self._use(found)
            self._stop()

    def _cell_done(self) -> bool:
        """Whether the cell's newest verdict says success."""
        link = self._link()
        link.drain()
        return link.verdict is not None and bool(link.verdict.data.get("success"))

    @property
    def episode_over(self) -> bool:
        """Whether the watchdog ended the episode."""
        return bool(self.over_reason)

    @property
    def end_reason(self) -> str:
        """The watchdog stopped the arms (:meth:`evaluate`'s reason says when and why)."""
        return "the watchdog stopped the arms"

    # -- the verdict ------------------------------------------------------------------------
    @property
    def margins(self) -> dict[str, float]:
        """The cell's planner margins (``env.margins``)."""
        return dict(self.given_margins)

    def evaluate(self) -> Evaluation:
        """The verdict on the session (see the module docstring)."""
        task = self._task
        self._link()
        if task is None or self.snap is None:
            raise GocError("env=ros2: reset(task, seed) first")
        info = self._info()
        if self.over_reason:
            return Evaluation(False, self.over_reason, info | {"judged_on": "watchdog"})
        verdict = self._cell_verdict()
        if verdict is not None:
            info |= {"judged_on": "cell", "cell_verdict": verdict}
            return Evaluation(bool(verdict["success"]), str(verdict.get("reason", "")), info)
        truth = self.snap.keypoints
        if truth:
            ok, why, violations = goal_verdict(task, truth, max(self.goal_slack, 1e-9))
            info |= {"judged_on": "truth", "goal_on_truth": ok, "violations_on_truth": violations}
            return Evaluation(ok, why, info)
        info["judged_on"] = "graph"  # the planner's completion decides (run_episode)
        return Evaluation(True, "", info)

    def _cell_verdict(self) -> dict[str, Any] | None:
        """The cell's newest verdict, one after the arms stopped where it publishes any."""
        link = self._link()
        link.drain()
        if link.verdict is None:
            return None
        stopped_at = time.monotonic_ns()
        deadline = time.monotonic() + self.frame_timeout
        while link.verdict.received < stopped_at and time.monotonic() < deadline:
            link.wait(deadline - time.monotonic())
            link.drain()
        return dict(link.verdict.data)

    def _info(self) -> dict[str, Any]:
        link, s = self._link(), self.stats
        observer = link.observer
        cams = observer.report()
        states = observer.counts[self.topics.sensors.joint_states]
        received = cams[sorted(cams)[0]]["color_frames"] if cams else states
        dropped = sum(c["dropped_unused"] for c in cams.values())
        return {
            "latency_s": s.latency(),
            "frames_received": int(received),
            "frames_used": s.used,
            "frames_skipped": s.skipped + dropped,
            "messages_lost": link.lost(),
            "commands_published": s.published,
            "stale_commands": s.stale,
            "watchdog": list(s.watchdog),
            "sim_time": self.on_sim_time,
            "cameras": cams,
            "domain_id": self.domain_id,
            "record": str(self.record) if self.record else None,
        }

    def disturb(self, kind: str, **params: Any) -> dict[str, Any]:
        """Disturbances cannot be applied to a live cell from here.

        Raises:
            ConfigError: Always.
        """
        raise ConfigError(
            f"env=ros2 cannot apply disturbance {kind!r}: disturb the cell by hand; "
            "use disturbance=none"
        )

    # -- the end ----------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the arms, finish the recording and close the bus (idempotent).

        The arms get a stop unless the last thing they were sent was one; ``goc run``
        calls this also after an exception or Ctrl-C in the episode.
        """
        link = self.link
        cameras = sorted(link.observer.cameras) if link is not None else []
        try:
            if link is not None and not self.stopped:
                self._stop()
        finally:
            self.link = None
            try:
                self._close_recording(cameras)
            finally:
                if link is not None:
                    link.close()

    def _close_recording(self, cameras: list[str]) -> None:
        """Finish the recording (dropped when the session never had an observation)."""
        recorder, self.recorder = self.recorder, None
        if recorder is None:
            return
        if self.snap is None or self._task is None:
            recorder.abort()
            return
        report = recorder.close(self._scene(self._task, cameras))
        log.info(
            "env=ros2: session recorded into %s (%d messages)", report["path"], report["messages"]
        )

    def _scene(self, task: TaskGraph, cameras: list[str]) -> dict[str, Any]:
        """The scene metadata of the recording (what a replay checks and adopts)."""
        objects = {
            n: {"id": int(o["id"]), "half": None if o.get("half") is None else list(o["half"])}
            for n, o in self.objects.items()
        }
        return {
            "task": task.name,
            "agents": [a.name for a in task.agents],
            "world": self.name,
            "control_dt": self.control_dt,
            "margins": self.margins,
            "goal_slack": self.goal_slack,
            "tool_rotations": bool(self.last_obs and self.last_obs.tool_rotations is not None),
            "cameras": {c: {"extrinsic": None} for c in cameras},
            "objects": objects,
        }

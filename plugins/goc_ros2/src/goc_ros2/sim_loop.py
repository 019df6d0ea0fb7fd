"""``goc robot-sim``'s episode: publish, wait for the planner's commands, step.

Every control period :class:`RobotSim` publishes the world's observation
(:class:`goc_ros2.cell_publisher.CellPublisher`) and steps the world by the commands it
received (:class:`goc_ros2.command_inbox.CommandInbox`).

Pacing: in real time (the kinematic world) one step per ``control_dt`` of wall time
(``time.monotonic``; a step whose period had already passed counts as late, and the
schedule restarts from it). On sim time (``/clock``, ROS 2's ``use_sim_time``) robot-sim
waits after each observation until every arm's answer to it arrived (a twist or pose whose
header stamp equals the observation's) or ``command_timeout`` [s, wall] passed, then
steps: a slow simulator and the planner run in lockstep.

The episode ends at ``max_time`` of world time, when the world ends it, or on SIGTERM or
SIGINT (the ``stop`` event): the arms then hold (no further step) and the last observation
is out; :meth:`SimResult.verdict` is the world's verdict with the loop's counts.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from goc_framework.interfaces.world import Observation, World
from goc_framework.model.graph import TaskGraph
from goc_ros2.cell_publisher import NS, CellPublisher
from goc_ros2.command_inbox import CommandInbox, FreshRule
from goc_ros2.dds import Bus
from goc_ros2.sim_settings import Settings

log = logging.getLogger("goc.robot_sim")

POLL_S = 0.1
"""Longest one wait for commands on sim time [s, wall]: how soon a signal is seen."""


@dataclass
class SimResult:
    """How the episode went.

    Attributes:
        ended: ``max_time``, ``episode_over`` or ``signal``.
        t: The world time at the end [s].
        steps: Steps taken.
        late_steps: Real time: steps taken after their period had passed.
        timeouts: Sim time: steps taken without every arm's answer.
        holds: Per agent, how many times it began to hold.
        held_steps: Per agent, steps it held.
        published: Observations published.
    """

    ended: str
    t: float
    steps: int
    late_steps: int
    timeouts: int
    holds: dict[str, int]
    held_steps: dict[str, int]
    published: int

    def verdict(self, world: World, sim_time: bool) -> dict[str, Any]:
        """``verdict.json``: the world's ``evaluate()`` and this result's counts."""
        evaluation = world.evaluate()
        return {
            "success": bool(evaluation.success),
            "reason": evaluation.reason,
            "info": evaluation.info,
            "world": world.name,
            "sim_time": sim_time,
            "ended": self.ended,
            "t": self.t,
            "steps": self.steps,
            "late_steps": self.late_steps,
            "timeouts": self.timeouts,
            "holds": sum(self.holds.values()),
            "held_steps": sum(self.held_steps.values()),
            "holds_by_agent": self.holds,
            "held_steps_by_agent": self.held_steps,
            "published": self.published,
        }


class RobotSim:
    """One episode of a world served on the wire (see the module docstring).

    Args:
        world: The world (not reset yet).
        bus: The DDS bus.
        settings: The ``robot_sim`` node.
        agents: The task's agent names, in order.
        stop: Set to end the episode (the signal handlers set it).
    """

    def __init__(
        self,
        world: World,
        bus: Bus,
        settings: Settings,
        agents: Sequence[str],
        stop: threading.Event,
    ) -> None:
        self.world, self.bus, self.settings, self.stop = world, bus, settings, stop
        self.sim_time = settings.on_sim_time(world)
        topics = settings.topic_set()
        self.cell = CellPublisher(bus, topics, agents, settings.profile, self.sim_time)
        self.inbox = CommandInbox(bus, topics, agents)
        self.fresh = FreshRule(settings.hold_timeout, self.sim_time)
        self.steps = self.late = self.timeouts = 0
        self._deadline = 0.0
        self._waiting = False

    def run(self, task: TaskGraph, seed: int) -> SimResult:
        """Reset the world, then publish, wait, step until the episode ends."""
        world, dt = self.world, float(self.world.control_dt)
        obs = world.reset(task, seed)
        convention = self.settings.tool_convention(obs)
        stamp = self.cell.publish(obs)
        log.info(
            "robot-sim: %s, %s, %d agent(s), on %s, control_dt %.3f s, convention %s",
            world.name,
            task.name,
            len(obs.q),
            "sim time (/clock)" if self.sim_time else "real time",
            dt,
            convention,
        )
        self._deadline = time.monotonic() + dt
        while (ended := self._ended(obs)) is None:
            if self.sim_time:
                self._await_answers(stamp)
            else:
                self._await_period(dt)
            if self.stop.is_set():
                continue
            self.inbox.drain(stamp)
            command = self.inbox.command(obs, dt, self.fresh.at(obs.t), convention)
            obs = world.step(command)
            self.steps += 1
            stamp = self.cell.publish(obs)
            self.cell.publish_verdict(world.evaluate(), obs.t)
        return SimResult(
            ended=ended,
            t=float(obs.t),
            steps=self.steps,
            late_steps=self.late,
            timeouts=self.timeouts,
            holds={a.agent: a.stalls for a in self.inbox.arms},
            held_steps={a.agent: a.held_steps for a in self.inbox.arms},
            published=self.cell.published,
        )

    def _ended(self, obs: Observation) -> str | None:
        """Why the episode is over, or ``None``."""
        if self.stop.is_set():
            return "signal"
        max_time = self.settings.max_time
        if max_time is not None and obs.t >= max_time:
            return "max_time"
        return "episode_over" if self.world.episode_over else None

    def _await_period(self, dt: float) -> None:
        """Real time: sleep until this step's period is over (a late step restarts it)."""
        now = time.monotonic()
        if now > self._deadline:
            if self.late == 0:
                log.warning(
                    "step %d is %.1f ms late: the world (or the machine) is slower than real "
                    "time; robot_sim.sim_time=true steps in lockstep with the planner",
                    self.steps + 1,
                    1e3 * (now - self._deadline),
                )
            self.late += 1
            self._deadline = now
        else:
            self.stop.wait(self._deadline - now)
        self._deadline += dt

    def _await_answers(self, stamp: int) -> None:
        """Sim time: wait until every arm answered ``stamp`` or ``command_timeout`` passed."""
        deadline = time.monotonic() + self.settings.command_timeout
        subs = self.inbox.subscriptions
        self.inbox.drain(stamp)
        while not self.stop.is_set() and not self.inbox.answered(stamp):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self._timed_out(stamp)
                return
            self.bus.wait(subs, min(remaining, POLL_S))
            self.inbox.drain(stamp)
        self._waiting = False

    def _timed_out(self, stamp: int) -> None:
        """Count a step without every answer; log the first of a run of them."""
        self.timeouts += 1
        if not self._waiting:
            missing = [a.agent for a in self.inbox.arms if stamp not in a.answered]
            log.info(
                "no answer from %s to t=%.3f s within command_timeout=%g s; stepping "
                "without it (logged once until answers come again)",
                ", ".join(missing),
                stamp / NS,
                self.settings.command_timeout,
            )
        self._waiting = True

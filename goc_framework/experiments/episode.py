"""One episode: world <-> perception <-> planner, with disturbances, records and metrics."""

from __future__ import annotations

import gc
import logging
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from goc_framework.errors import ConfigError
from goc_framework.experiments.metrics import summarize
from goc_framework.experiments.tracking import TrackingMonitor
from goc_framework.interfaces.events import Disturbance as DisturbanceEvent
from goc_framework.interfaces.events import Event, Progress
from goc_framework.interfaces.options import ParameterError, real_param
from goc_framework.interfaces.perception import Perception
from goc_framework.interfaces.planner import CycleRecord, Planner, stamp
from goc_framework.interfaces.viz import CycleView, EpisodeStart, Visualizer
from goc_framework.interfaces.world import Observation, World
from goc_framework.model.graph import TaskGraph, with_workspaces

log = logging.getLogger(__name__)


@dataclass
class Disturbance:
    """A disturbance applied once during the episode.

    Attributes:
        kind: ``"none"`` or a kind the world's ``disturb`` knows (``knock_out``, ...).
        at_time: Apply at this world time [s], or
        after_node: apply ``delay`` seconds after this node completes (``"grasp"``: after
            the first completed node that closes a gripper).
        delay: See ``after_node`` [s].
        params: Passed to ``World.disturb``.

    Raises:
        ConfigError: A kind that is not a string, ``at_time`` or ``delay`` not a finite number
            >= 0, ``after_node`` not a string, ``params`` not a mapping, or neither ``at_time``
            nor ``after_node`` for a kind other than ``none`` (a
            :class:`~goc_framework.interfaces.options.ParameterError` naming the field).
    """

    kind: str = "none"
    at_time: float | None = None
    after_node: str | None = None
    delay: float = 0.0
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.kind, str):
            raise ParameterError("kind", f" must be a disturbance name, got {self.kind!r}")
        if self.at_time is not None:
            self.at_time = real_param("at_time", self.at_time, low=0.0)
        if self.after_node is not None and not isinstance(self.after_node, str):
            raise ParameterError("after_node", f" must be a node id, got {self.after_node!r}")
        self.delay = real_param("delay", self.delay, low=0.0)
        if not isinstance(self.params, Mapping):
            raise ParameterError("params", f" must be a mapping, got {self.params!r}")
        if self.kind != "none" and self.at_time is None and self.after_node is None:
            raise ConfigError(f"disturbance {self.kind!r} needs `at_time` or `after_node`")


@dataclass
class EpisodeResult:
    """Metrics, one record per cycle, and the event log."""

    metrics: dict[str, Any]
    records: list[CycleRecord]
    events: list[Event]


class _Trigger:
    """Decides when a :class:`Disturbance` fires."""

    def __init__(self, dist: Disturbance, task: TaskGraph) -> None:
        self.dist = dist
        self.task = task
        self.due: float | None = dist.at_time
        self.fired = dist.kind == "none"

    def update(self, rec: CycleRecord) -> None:
        if self.fired or self.due is not None or self.dist.after_node is None:
            return
        for ev in rec.events:
            if isinstance(ev, Progress) and self._matches(ev.node):
                self.due = rec.t + self.dist.delay

    def _matches(self, node: str) -> bool:
        if self.dist.after_node == "grasp":
            return self.task.nodes[node].gripper == "close"
        return node == self.dist.after_node

    def ready(self, t: float) -> bool:
        return not self.fired and self.due is not None and t >= self.due


@contextmanager
def frozen_heap() -> Iterator[None]:
    """Keep every object that exists now out of the garbage collector's full collections.

    A simulator's scene and a planner's problems are millions of long-lived objects; a
    full (generation 2) collection that walks them pauses the process for 50-150 ms in the
    ManiSkill world, which lands in whichever control cycle it interrupts. After
    ``gc.collect(1); gc.freeze()`` collections walk only what the loop creates (measured:
    14 collections, 4 ms in all, over a ManiSkill block-stacking episode). Only the young
    generations are collected first (a full collection of such a heap costs about 170 ms
    per episode); old garbage frozen with the rest is unfrozen on exit with everything
    else, and later collections reclaim it.
    """
    gc.collect(1)
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def run_episode(
    world: World,
    perception: Perception,
    planner: Planner,
    task: TaskGraph,
    seed: int,
    max_time: float,
    disturbances: list[Disturbance] | None = None,
    on_step: Callable[[float, int], None] | None = None,
    on_observation: Callable[[World, Observation], None] | None = None,
    viz: Visualizer | None = None,
    solves: Callable[[], Mapping[str, Any]] | None = None,
) -> EpisodeResult:
    """Run one episode until the planner finishes or gives up, or ``max_time`` passes.

    The verdict comes from ``world.evaluate()`` (the world's own state), never from the
    planner's bookkeeping.

    Args:
        world: The world to act in.
        perception: Turns the world's observations into keypoints.
        planner: The planner under test.
        task: The task graph.
        seed: Seed of the world's reset.
        max_time: World time limit [s].
        disturbances: Disturbances to apply during the episode.
        on_step: Called after every cycle with the world time [s] and the number of
            cycles so far (a progress bar, for instance).
        on_observation: Called with the world and every observation it returns (the
            first, then one per step), before perception sees it (``goc record`` writes
            them).
        viz: Shown the episode's start, every cycle and the metrics
            (:mod:`goc_framework.interfaces.viz`); the caller closes it.
        solves: Called after every cycle for the cycle's solver calls per slot (a
            :class:`~goc_framework.experiments.viz.SolveTap`'s ``drain``), given to ``viz``.

    Returns:
        The episode's metrics, per-cycle records and events.
    """
    triggers = [_Trigger(d, task) for d in disturbances or [] if d.kind != "none"]
    obs = world.reset(task, seed)
    if on_observation is not None:
        on_observation(world, obs)
    perception.reset(task)
    truth, obs = obs, perception.observe(obs)
    planner.adopt_margins(world.margins)
    try:
        set_up = stamp()
        planner.reset(with_workspaces(task, world.workspaces), obs)
        reset_wall, reset_cpu = time.perf_counter() - set_up[0], time.thread_time() - set_up[1]
        if viz is not None:
            viz.on_reset(EpisodeStart(task, world, planner, truth, obs, int(seed)))
        records: list[CycleRecord] = []
        events: list[Event] = []
        tracking = TrackingMonitor(world.tracking_limits, task.num_agents)
        q_prev = np.asarray(obs.q, float).copy()
        length = 0.0
        makespan: float | None = None
        with frozen_heap():
            while obs.t < max_time:
                out = planner.step(obs)
                records.append(out.record)
                world.note_cycle(out.record)
                first_event = len(events)
                events.extend(out.record.events)
                before, obs = obs, world.step(out.command)
                for fault in tracking.update(before, out.command, obs):
                    events.append(fault)
                    log.warning(
                        "agent %s: arm off its command by %.3f m since t=%.2f s",
                        task.agents[fault.agent].name,
                        fault.error,
                        fault.since,
                    )
                for trig in triggers:
                    trig.update(out.record)
                    if trig.ready(obs.t):
                        info = world.disturb(trig.dist.kind, **trig.dist.params)
                        events.append(DisturbanceEvent(info))
                        trig.fired = True
                        log.info("disturbance %s at t=%.2f s", trig.dist.kind, obs.t)
                if on_observation is not None:
                    on_observation(world, obs)
                if viz is not None:
                    cycle_solves = solves() if solves is not None else {}
                    viz.on_cycle(
                        CycleView(
                            len(records) - 1,
                            truth,
                            before,
                            out.command,
                            out.record,
                            events[first_event:],
                            obs,
                            planner,
                            world,
                            cycle_solves,
                        )
                    )
                truth, obs = obs, perception.observe(obs)
                length += float(
                    np.linalg.norm(np.asarray(obs.q)[:, :3] - q_prev[:, :3], axis=1).sum()
                )
                q_prev = np.asarray(obs.q, float).copy()
                if on_step is not None:
                    on_step(float(obs.t), len(records))
                if planner.done:
                    makespan = obs.t
                    if planner.status == "done":
                        world.settle()
                    break
                if world.episode_over:
                    break
    finally:
        planner.close()
    verdict = world.evaluate()
    reason = verdict.reason
    if planner.status == "infeasible":
        reason = planner.reason
    elif planner.status == "running":
        limit = world.end_reason if world.episode_over else f"time limit of {max_time} s reached"
        reason = limit + (f"; {verdict.reason}" if verdict.reason else "")
    success = verdict.success and planner.status == "done"
    if not success and (faults := tracking.describe([a.name for a in task.agents])):
        reason = f"{reason}; {faults}" if reason else faults
    metrics = summarize(records, events)
    metrics["max_tracking_error_m"] = float(tracking.max_error.max(initial=0.0))
    metrics["planner_reset_s"], metrics["planner_reset_cpu_s"] = reset_wall, reset_cpu
    if perceived := perception.summary():
        metrics["perception"] = perceived
    metrics.update(
        success=bool(success),
        reason="" if success else reason,
        planner_status=planner.status,
        total_path_length_m=length,
        makespan_s=makespan if makespan is not None else obs.t,
        seed=int(seed),
        task=task.name,
        world={**verdict.info, **world.review(events)},
    )
    if viz is not None:
        viz.on_end(metrics)
    return EpisodeResult(metrics, records, events)

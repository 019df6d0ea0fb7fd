"""The interface of a visualiser plugin (``viz=NAME``): an episode's state, cycle by cycle.

A visualiser is registered under the ``goc_framework.viz`` entry-point group; its class is
built with its config node's keywords and the run directory (``run_dir``). The episode
calls :meth:`Visualizer.on_reset` once after the planner's reset, :meth:`Visualizer.on_cycle`
after every cycle (after the world stepped and any disturbance fired, before perception
sees the next observation), :meth:`Visualizer.on_end` with the metrics, and ``goc run``
calls :meth:`Visualizer.close` in every case, errors included.

Nothing here may change what the planner decides: a visualiser only reads.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from goc_framework.interfaces.events import Event
from goc_framework.interfaces.planner import CycleRecord, Planner
from goc_framework.interfaces.world import Command, Observation, World
from goc_framework.model.graph import TaskGraph

Solve = tuple[Any, Any]
"""``(problem, solution)`` of one solver call (types of :mod:`goc_framework.planning.slots`)."""


@dataclass(frozen=True)
class EpisodeStart:
    """What the episode starts from.

    Attributes:
        task: The task graph.
        world: The world (read it, never step it).
        planner: The planner, after its reset.
        truth: The world's first observation (true keypoints where the world knows them).
        observed: The same after perception (what the planner saw).
        seed: The world's seed.
    """

    task: TaskGraph
    world: World
    planner: Planner
    truth: Observation
    observed: Observation
    seed: int


@dataclass(frozen=True)
class CycleView:
    """One cycle, as a visualiser sees it.

    Attributes:
        index: The cycle's index, from 0.
        truth: The world's observation the cycle planned from (before perception).
        observed: What the planner saw: ``truth`` after perception (estimates, ages,
            confidences).
        command: The planner's command (its horizon trajectory).
        record: The planner's record of the cycle.
        events: Everything that happened in the cycle, in order: the planner's events, then
            tracking faults and disturbances.
        after: The world's observation once the command was applied (``t + control_dt``).
        solves: Per solver slot (``waypoint``, ``timing``, ``horizon``), the solver calls of
            the cycle in order; empty for a slot the planner did not call or for solvers
            the run could not observe.
        planner: The planner (after the cycle).
        world: The world (after the step).
    """

    index: int
    truth: Observation
    observed: Observation
    command: Command
    record: CycleRecord
    events: Sequence[Event]
    after: Observation
    planner: Planner
    world: World
    solves: Mapping[str, Sequence[Solve]] = field(default_factory=dict)


class Visualizer(ABC):
    """A visualiser of an episode (entry-point group ``goc_framework.viz``).

    Attributes:
        name: The plugin's name.
        file_name: The file it writes into the run directory (``run.rrd``), or ``""``.
    """

    name: str = ""
    file_name: str = ""

    @abstractmethod
    def on_reset(self, start: EpisodeStart) -> None:
        """The episode begins (the scene, the graph, the first estimates)."""

    @abstractmethod
    def on_cycle(self, cycle: CycleView) -> None:
        """One cycle happened."""

    def on_end(self, metrics: Mapping[str, Any]) -> None:  # noqa: B027 - optional hook
        """The episode ended with ``metrics`` (its ``metrics.json``). A no-op by default."""

    @abstractmethod
    def close(self) -> None:
        """Flush and close what it writes (called once, errors included)."""

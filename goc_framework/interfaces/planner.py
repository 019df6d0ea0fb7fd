"""The interface of a planner plugin: one step per control period, a command and a record."""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from goc_framework.interfaces.events import Event
from goc_framework.interfaces.world import TIGHTENING_MARGINS, Command, Observation
from goc_framework.model.graph import TaskGraph

Stamp = tuple[float, float]
"""A moment as ``(wall clock, the calling thread's CPU clock)`` [s] (:func:`stamp`)."""


@dataclass(frozen=True)
class Clocks:
    """The clocks a planner measures its cycles with.

    A planner takes them as a constructor argument (not a configuration key) so that a
    test can hand it virtual clocks that its fake solvers advance by known amounts; every
    planner reading is then exact and machine-independent. A waypoint solve's
    ``deadline`` (:meth:`~goc_framework.planning.slots.WaypointSolver.solve_until`) is a
    reading of :attr:`cpu`.

    Attributes:
        wall: Wall time [s] (default ``time.perf_counter``).
        cpu: The planner thread's CPU time [s] (default ``time.thread_time``).
    """

    wall: Callable[[], float] = time.perf_counter
    cpu: Callable[[], float] = time.thread_time


SYSTEM_CLOCKS = Clocks()
"""``time.perf_counter`` and ``time.thread_time``: what planners measure with by default."""


def stamp(clocks: Clocks = SYSTEM_CLOCKS) -> Stamp:
    """Now: the wall clock and the CPU clock of ``clocks`` [s], read in that order.

    :meth:`CycleRecord.stop` reads them in the reverse order, so a span's wall interval
    encloses its CPU interval.

    Args:
        clocks: What to read (default: ``time.perf_counter()`` and ``time.thread_time()``).
    """
    return clocks.wall(), clocks.cpu()


@dataclass
class CycleRecord:
    """What one cycle did (one row of ``cycles.csv``).

    Attributes:
        t: World time of the observation the cycle planned from [s].
        times: Wall time per stage (``waypoint``, ``timing``, ``horizon``, ``total``) [s].
        assign: The assignment the cycle ended with (subtask -> agent).
        remaining: ``R`` after the cycle, in topological order.
        events: What happened in the cycle (progress, backtracks, ...).
        failures: The stages whose solver failed.
        solves: Waypoint NLP solves in the cycle.
        cpu: CPU time of the planner's thread (``time.thread_time``, or the planner's
            :attr:`Clocks.cpu`) per stage, over the same spans and with the same keys as
            ``times`` [s]; empty for a planner that does not measure it. Time the thread
            waits (sleeps, I/O, other processes on the core) counts in ``times`` only.
    """

    t: float
    times: dict[str, float]
    assign: tuple[int, ...]
    remaining: tuple[str, ...]
    events: list[Event] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    solves: int = 0
    cpu: dict[str, float] = field(default_factory=dict)

    def stop(self, stage: str, start: Stamp, clocks: Clocks = SYSTEM_CLOCKS) -> None:
        """Record the wall and CPU time of ``stage`` since ``start`` (from :func:`stamp`).

        Args:
            stage: The key in :attr:`times` and :attr:`cpu` (``waypoint``, ``total``, ...).
            start: When the stage began, read from the same ``clocks``.
            clocks: What to read (default: ``time.thread_time()``, then
                ``time.perf_counter()``).
        """
        cpu = clocks.cpu()
        wall = clocks.wall()
        self.times[stage] = wall - start[0]
        self.cpu[stage] = cpu - start[1]


@dataclass
class CycleOutput:
    """The command for the world and the record of the cycle."""

    command: Command
    record: CycleRecord


class Planner(ABC):
    """A reactive planner: one :meth:`step` per control period.

    Attributes:
        status: ``"running"``, ``"done"`` (every node complete) or ``"infeasible"``.
        reason: Why the planner gave up, when it did.
    """

    name: str = ""
    status: str = "running"
    reason: str = ""

    @abstractmethod
    def reset(self, task: TaskGraph, obs: Observation) -> None:
        """Start an episode of ``task`` from its first observation."""

    @abstractmethod
    def step(self, obs: Observation) -> CycleOutput:
        """Plan one cycle."""

    @property
    def done(self) -> bool:
        """Whether the planner has finished or given up."""
        return self.status != "running"

    def close(self) -> None:  # noqa: B027 - optional
        """Release what :meth:`reset` started (worker processes, say); the episode is over.

        The episode runner calls it when an episode ends, also on an error or Ctrl-C;
        ``reset`` may be called again afterwards. The default has nothing to release.
        """

    def adopt_margins(self, margins: Mapping[str, float]) -> None:  # noqa: B027 - optional
        """Raise safety margins to at least a world's margins.

        See :attr:`~goc_framework.interfaces.world.World.margins`.

        The default ignores them (a planner without such margins).
        """


def safer(key: str, value: float, current: float) -> bool:
    """Whether a world's margin ``value`` for option ``key`` is safer than ``current``.

    Larger is safer, except for :data:`~goc_framework.interfaces.world.TIGHTENING_MARGINS`.
    """
    return value < current if key in TIGHTENING_MARGINS else value > current

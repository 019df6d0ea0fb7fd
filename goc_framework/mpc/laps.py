"""The wall and CPU time of a cycle's stages, and the cycle's record built from them."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from goc_framework.interfaces.events import Event
from goc_framework.interfaces.planner import Clocks, CycleRecord, Stamp

Lap = tuple[float, float]
"""``(wall, cpu)`` time of one stage [s]."""


def lap(start: Stamp, clocks: Clocks) -> Lap:
    """The wall and CPU time since ``start`` [s].

    ``start`` comes from :func:`~goc_framework.interfaces.planner.stamp`; the CPU clock is
    read first, so the wall interval encloses the CPU interval.
    """
    cpu = clocks.cpu()
    wall = clocks.wall()
    return wall - start[0], cpu - start[1]


def cycle_record(
    t: float,
    laps: Mapping[str, Lap],
    assign: tuple[int, ...],
    remaining: tuple[str, ...],
    events: Sequence[Event],
    failures: Sequence[str],
    solves: int,
) -> CycleRecord:
    """The record of one cycle from what its stages returned.

    Args:
        t: The observation's time [s].
        laps: Stage (``waypoint``, ``timing``, ``horizon``, ``total``) -> its :data:`Lap`.
        assign: The assignment the cycle ended with.
        remaining: ``R`` after the cycle, in topological order.
        events: What happened, in order.
        failures: The stages whose solver failed.
        solves: Waypoint NLP solves in the cycle.
    """
    times = {k: wall for k, (wall, _) in laps.items()}
    cpu = {k: c for k, (_, c) in laps.items()}
    return CycleRecord(t, times, assign, remaining, list(events), list(failures), solves, cpu)

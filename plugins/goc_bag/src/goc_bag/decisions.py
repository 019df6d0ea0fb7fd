"""A run's decisions: what the planner decided at which cycle, without timings or floats.

A decision is one cycle event (``progress`` of a node, ``backtrack`` of a node over a cut
edge, ``reassign`` of the agents, ``infeasible``) reduced to its discrete fields: type,
node, edge, acting agents, and the assignment before and after. Two runs made the same
decisions when their :func:`decisions` lists are equal (same events at the same cycle
indices, in the same order).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

DISCRETE = ("type", "node", "edge", "agents", "from", "to")
PLANNER_EVENTS = ("progress", "backtrack", "reassign", "infeasible")
"""The events a planner's cycle records (a world's own, faults and disturbances, are not)."""
"""The fields of an event that make a decision (``t``, ``violation`` are left out)."""


def _discrete(event: Mapping[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in event.items() if k in DISCRETE}


def decisions(records: Sequence[Any]) -> list[dict[str, Any]]:
    """One row per cycle with events: ``{cycle, t, events}`` (events reduced, see above).

    Args:
        records: The run's :class:`~goc_framework.interfaces.planner.CycleRecord` list.
    """
    return [
        {"cycle": i, "t": float(r.t), "events": [_discrete(e) for e in r.events]}
        for i, r in enumerate(records)
        if r.events
    ]


def same_decisions(a: Sequence[dict[str, Any]], b: Sequence[dict[str, Any]]) -> str:
    """Where two decision lists first differ ("" when equal); ``t`` is not compared.

    Args:
        a: Rows of :func:`decisions` (the recorded run, say).
        b: Rows of :func:`decisions` (the replay).
    """
    for i, (ra, rb) in enumerate(zip(a, b, strict=False)):
        if ra["cycle"] != rb["cycle"] or ra["events"] != rb["events"]:
            return (
                f"row {i}: cycle {ra['cycle']} {ra['events']} != cycle {rb['cycle']} {rb['events']}"
            )
    if len(a) != len(b):
        longer = a if len(a) > len(b) else b
        extra = longer[min(len(a), len(b))]
        return f"{len(a)} != {len(b)} rows; first extra: cycle {extra['cycle']} {extra['events']}"
    return ""


def same_events(recorded: Sequence[dict[str, Any]], events: Sequence[Mapping[str, Any]]) -> str:
    """Where a run's events first differ from the recorded decisions ("" when the same).

    Compares the sequence of reduced events (type, node, edge, agents, assignments), not
    the cycles they fell in or their times.

    Args:
        recorded: Rows of :func:`decisions` (the recorded run).
        events: The other run's events, in order.
    """
    a = [e for row in recorded for e in row["events"]]
    b = [_discrete(e) for e in events if e.get("type") in PLANNER_EVENTS]
    for i, (ea, eb) in enumerate(zip(a, b, strict=False)):
        if ea != eb:
            return f"event {i}: recorded {ea} != {eb}"
    if len(a) != len(b):
        return f"{len(a)} recorded events, {len(b)} in this run"
    return ""

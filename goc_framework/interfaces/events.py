"""What a planner or a world reports happened during an episode, as typed events.

Every event is a frozen dataclass with the world time ``t`` [s] at which it happened.
:meth:`Event.as_dict` is its record in ``events.json`` (``type`` first, then the fields in
their declared order). Events also read like that record (``ev["node"]``,
``ev.get("kind")``), so code that only reads ``events.json`` and code that holds the
objects see one shape; code inside the framework reads the attributes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar


@dataclass(frozen=True)
class Event(Mapping[str, Any]):
    """Base of all events: the ``type`` tag and the record as a read-only mapping."""

    type: ClassVar[str] = ""

    def as_dict(self) -> dict[str, Any]:
        """The record in ``events.json``: ``{"type": ..., **fields}``."""
        out: dict[str, Any] = {"type": self.type}
        for f in dataclasses.fields(self):
            out[f.name] = getattr(self, f.name)
        return out

    def __getitem__(self, key: str) -> Any:
        return self.as_dict()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.as_dict())

    def __len__(self) -> int:
        return len(self.as_dict())


@dataclass(frozen=True)
class Progress(Event):
    """Node ``node`` completed (left ``R``), acted on by ``agents``."""

    type: ClassVar[str] = "progress"
    node: str
    agents: list[int]
    t: float


@dataclass(frozen=True)
class Backtrack(Event):
    """A cut edge's constraint was violated by ``violation``: ``node`` returns to ``R``.

    Attributes:
        node: The edge's source, which is to be done again.
        edge: ``"source->target"``.
        agents: The agents assigned to ``node``.
        violation: The constraint's violation (its ``phi`` beyond ``tol``) [m or rad].
        t: World time [s].
    """

    type: ClassVar[str] = "backtrack"
    node: str
    edge: str
    agents: list[int]
    violation: float
    t: float


@dataclass(frozen=True)
class Reassign(Event):
    """The assignment search changed the assignment ``from`` -> ``to`` (subtask -> agent)."""

    type: ClassVar[str] = "reassign"
    from_: list[int]
    to: list[int]
    t: float

    def as_dict(self) -> dict[str, Any]:
        """The record, with ``from`` for the Python-reserved field name."""
        return {"type": self.type, "from": self.from_, "to": self.to, "t": self.t}


@dataclass(frozen=True)
class Infeasible(Event):
    """The planner gave up: ``reason``.

    Attributes:
        reason: Why, in words.
        t: World time [s].
        node: The node it cannot do, where it knows one (a point outside the reach of
            every agent allowed to act there); ``""`` otherwise.
        agents: The agents allowed to act at ``node`` (indices); empty without a node.
    """

    type: ClassVar[str] = "infeasible"
    reason: str
    t: float
    node: str = ""
    agents: list[int] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """The record; ``node`` and ``agents`` only when the planner named a node."""
        out: dict[str, Any] = {"type": self.type, "reason": self.reason, "t": self.t}
        if self.node:
            out["node"], out["agents"] = self.node, list(self.agents)
        return out


@dataclass(frozen=True)
class TrackingFault(Event):
    """An agent's arm stayed off its command for longer than its world allows.

    Attributes:
        agent: The agent's index.
        error: Largest distance in the judged window between where a command put the
            gripper and where it was [m].
        progress: Share of the commanded travel the gripper made good in that window.
        since: Start of the evidence: the first check off the path, else the window's start
            [s].
        t: World time the fault was declared [s].
    """

    type: ClassVar[str] = "tracking_fault"
    agent: int
    error: float
    progress: float
    since: float
    t: float


@dataclass(frozen=True)
class Disturbance(Event):
    """A world applied a disturbance; ``info`` is what the world reports of it.

    The record is the world's own report, which names at least the disturbance's
    ``kind`` (``knock_out``, ``relocate``, ...) and its time ``t``.
    """

    type: ClassVar[str] = "disturbance"
    info: Mapping[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """The world's report, with ``type`` added where the world did not set it."""
        out = dict(self.info)
        out.setdefault("type", self.type)
        return out

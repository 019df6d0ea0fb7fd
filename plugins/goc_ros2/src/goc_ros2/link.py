"""The planner's end of the wire: subscriptions into an observer, publishers, the cell's clock.

:class:`CellLink` owns the subscriptions (:class:`goc_ros2.dds.Subscription`) of what an
:class:`~goc_ros2.observer.Observer` needs, ``/clock`` and the cell's verdict, and the
publishers of the commands. :meth:`CellLink.drain` takes every message that arrived into
the observer (and the session's recording); :meth:`CellLink.wait` blocks until one arrives
(:meth:`goc_ros2.dds.Bus.wait`), never spinning. Cameras a configuration does not list are
found on the bus's discovery data (:class:`TopicDiscovery`).
"""

from __future__ import annotations

import contextlib
import json
import logging
import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from goc_framework.errors import GocError
from goc_ros2.dds import Bus, Subscription
from goc_ros2.observer import COMPRESSED, LATCHED, RELIABLE, SENSOR, Observer, Wanted
from goc_ros2.session_bag import SessionBag
from goc_ros2.topics import CLOCK, STRING, VERDICT, CellTopics

log = logging.getLogger(__name__)


@dataclass
class Verdict:
    """The cell's latest verdict.

    Attributes:
        data: The JSON object it published.
        received: When it arrived, monotonic [ns].
    """

    data: dict[str, Any]
    received: int


class TopicDiscovery:
    """The topics other participants on the bus's domain publish (DDS discovery data).

    Args:
        bus: The bus whose participant reads the built-in ``DCPSPublication`` topic.
    """

    def __init__(self, bus: Bus) -> None:
        from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication

        self.reader: Any = BuiltinDataReader(bus.participant, BuiltinTopicDcpsPublication)
        self.seen: set[str] = set()

    def topics(self) -> set[str]:
        """Every ROS topic (``/x`` of DDS ``rt/x``) a publication was discovered on so far."""
        if self.reader is not None:
            for sample in self.reader.take(N=256):
                name = str(sample.topic_name)
                if name.startswith("rt/"):
                    self.seen.add("/" + name[3:])
        return set(self.seen)

    def close(self) -> None:
        """Delete the reader (before its bus closes)."""
        from cyclonedds.core import Entity

        reader, self.reader = self.reader, None
        if reader is not None and Entity._entities.pop(reader._ref, None) is not None:
            with contextlib.suppress(Exception):
                reader._delete(reader._ref)


class CellLink:
    """Subscriptions, publishers and the clock of one session (see the module docstring).

    Args:
        bus: The DDS bus.
        topics: The cell's topics.
        observer: Where the sensor messages go.
        recorder: The session's recording (``None``: none).
    """

    def __init__(
        self, bus: Bus, topics: CellTopics, observer: Observer, recorder: SessionBag | None
    ) -> None:
        self.bus, self.topics, self.observer, self.recorder = bus, topics, observer, recorder
        self.subscriptions: dict[str, Subscription] = {}
        self.publishers: dict[str, Any] = {}
        self.latched: set[str] = {topics.sensors.tf_static}
        self.clock_ns: int | None = None
        self.clock_wall = 0
        self.verdict: Verdict | None = None
        self.discovery: TopicDiscovery | None = None
        self.subscribe(observer.wanted())
        self._subscribe(Wanted(topics.clock, CLOCK, SENSOR))
        self._subscribe(Wanted(VERDICT, STRING, RELIABLE))

    # -- subscriptions --------------------------------------------------------------------
    def subscribe(self, wanted: Iterable[Wanted]) -> None:
        """Subscribe to each of ``wanted`` not subscribed yet."""
        for w in wanted:
            self._subscribe(w)

    def _subscribe(self, wanted: Wanted) -> None:
        if wanted.topic not in self.subscriptions:
            self.subscriptions[wanted.topic] = self.bus.subscribe(
                wanted.topic, wanted.msgtype, qos=wanted.qos
            )
            if wanted.qos == LATCHED:
                self.latched.add(wanted.topic)

    def discover_cameras(self) -> list[str]:
        """Add the cameras found publishing on the colour topic template; return the new."""
        if self.discovery is None:
            self.discovery = TopicDiscovery(self.bus)
        found = [t.removesuffix(COMPRESSED["color"]) for t in self.discovery.topics()]
        new = [c for c in self.topics.sensors.cameras_in(found) if c not in self.observer.cameras]
        for camera in new:
            self.subscribe(self.observer.add_camera(camera))
            log.info("env=ros2: camera %r found", camera)
        return new

    def stop_discovery(self) -> None:
        """Stop looking for cameras (the set is fixed at the first observation)."""
        if self.discovery is not None:
            self.discovery.close()

    # -- receiving ------------------------------------------------------------------------
    def drain(self) -> int:
        """Take every message that arrived into the observer, the clock and the recording.

        The observer expects true keypoints while a publisher of them is matched.

        Returns:
            How many messages were taken.

        Raises:
            GocError: A message the observer cannot file (naming its topic).
        """
        taken = 0
        truth = self.subscriptions.get(self.topics.sensors.keypoints)
        self.observer.truth_expected = truth is not None and truth.matched > 0
        for topic, sub in list(self.subscriptions.items()):
            for message, received in sub.take():
                taken += 1
                if self.recorder is not None:
                    self.recorder.write(topic, message, received, topic in self.latched)
                self._route(topic, message, received)
        return taken

    def _route(self, topic: str, message: Any, received: int) -> None:
        if topic == self.topics.clock:
            stamp = clock_of(message)
            if self.clock_ns is None or stamp > self.clock_ns:
                self.clock_ns, self.clock_wall = stamp, received
        elif topic == VERDICT:
            self._take_verdict(message, received)
        else:
            self.observer.feed(topic, message, received)

    def _take_verdict(self, message: Any, received: int) -> None:
        try:
            data = json.loads(message.data)
        except (json.JSONDecodeError, RecursionError) as exc:
            log.warning("env=ros2: a verdict on %s is not JSON (%s): ignored", VERDICT, exc)
            return
        if not isinstance(data, dict) or not isinstance(data.get("success"), bool):
            log.warning("env=ros2: a verdict on %s has no boolean 'success': ignored", VERDICT)
            return
        self.verdict = Verdict(data, received)

    def wait(self, timeout_s: float) -> bool:
        """Block until a message arrives or ``timeout_s`` [s] passes; whether one arrived."""
        return self.bus.wait(self.subscriptions.values(), max(0.0, timeout_s))

    def lost(self) -> int:
        """Messages the subscriptions lost (DDS sample lost or rejected, undecodable)."""
        return sum(s.lost for s in self.subscriptions.values())

    # -- publishing -----------------------------------------------------------------------
    def publisher(self, topic: str, msgtype: str) -> None:
        """Create the (reliable) publisher of ``topic`` now, so that it is matched early."""
        if topic not in self.publishers:
            self.publishers[topic] = self.bus.publisher(topic, msgtype, qos=RELIABLE)

    def publish(self, topic: str, message: Any) -> None:
        """Publish ``message`` on ``topic`` (and record it).

        Raises:
            GocError: The publish failed (the bus is closed).
        """
        self.publisher(topic, message.__msgtype__)
        self.publishers[topic].publish(message)
        if self.recorder is not None:
            self.recorder.write(topic, message, time.monotonic_ns())

    def matched(self, topic: str) -> int:
        """How many of the cell's endpoints ``topic``'s publisher is matched with."""
        return self.bus.matched(topic)

    def close(self) -> None:
        """Stop discovery and close the bus (idempotent)."""
        self.stop_discovery()
        try:
            self.bus.close()
        except GocError as exc:  # only from a callback thread, which this never is
            log.warning("env=ros2: closing the bus: %s", exc)


def clock_of(message: Any) -> int:
    """A ``rosgraph_msgs/Clock``'s time [ns]."""
    return int(message.clock.sec) * 1_000_000_000 + int(message.clock.nanosec)

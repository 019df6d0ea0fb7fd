"""ROS 2's wire protocol without ROS: rosbags messages over Eclipse Cyclone DDS.

A ROS 2 node is a DDS participant. A ROS topic ``/x`` is the DDS topic ``rt/x``
(:func:`goc_ros2.topics.dds_name`), a ROS type ``pkg/msg/Name`` the DDS type
``pkg::msg::dds_::Name_`` (:func:`dds_typename`), and a sample is the message in CDR
(XCDR1, little endian, encapsulation header ``00 01 00 00``): exactly what rosbags'
``serialize_cdr`` writes. :class:`Bus` publishes and subscribes rosbags message objects
(``goc_bag.messages``) with that naming, so a real ROS 2 node (``rmw_cyclonedds_cpp``, or
any RMW speaking standard DDS) on the same domain and network sees them.

Samples travel as rosbags' CDR bytes: a publish serialises once with rosbags (numpy
arrays are copied, not iterated) and hands the bytes to Cyclone; a received sample's bytes
go straight to rosbags. :func:`idl_type` builds the cyclonedds ``IdlStruct`` of each type
from the typestore's field definitions: the DDS topic needs it (type name, XTypes type
information), and :func:`to_idl` / :func:`from_idl` copy between the two representations
field by field (tests, or a caller that wants cyclonedds objects).

QoS (:data:`QOS`) follow ROS 2's profiles, so a ROS 2 endpoint of the same profile matches:
``sensor`` (``rclcpp::SensorDataQoS``: best effort, keep last 5, volatile), ``reliable``
(ROS 2's default: reliable, keep last 10, volatile) and ``latched`` (reliable, transient
local, keep last 1: ``/tf_static``). DDS matching rules apply: a best-effort reader matches
a reliable writer (and gets best-effort delivery), a reliable reader does *not* match a
best-effort writer; a volatile reader matches a transient-local writer (without history),
a transient-local reader does *not* match a volatile writer.

Threads: Cyclone delivers received samples on its own threads; :class:`Subscription`
takes and decodes them there (the receive time is taken then), and runs the optional
callback on that thread. Keep callbacks short; never close the bus from one.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import numpy as np
from cyclonedds import _clayer
from cyclonedds.core import DDSException, Entity, InstanceState, Listener, SampleState, ViewState
from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.idl import IdlStruct, make_idl_struct
from cyclonedds.idl import types as idl
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration
from goc_bag.messages import TYPESTORE
from rosbags.interfaces import Nodetype

from goc_framework.errors import ConfigError, GocError, choices
from goc_ros2.topics import dds_name

_LOG = logging.getLogger(__name__)

QOS = ("sensor", "reliable", "latched")
"""QoS profile names: ROS 2's sensor-data, default and latched (transient local) profiles."""

DOMAIN_IDS = range(0, 233)
"""Domain ids ROS 2 allows (``ROS_DOMAIN_ID``: 0..232, by the ports DDS derives from it)."""

LOOPBACK_CONFIG = (
    '<CycloneDDS><Domain id="any"><General><Interfaces><NetworkInterface name="lo"/>'
    "</Interfaces><AllowMulticast>false</AllowMulticast></General><Discovery>"
    "<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>20"
    '</MaxAutoParticipantIndex><Peers><Peer address="127.0.0.1"/></Peers></Discovery>'
    "</Domain></CycloneDDS>"
)
"""Cyclone DDS on this machine only: the loopback interface, unicast discovery, no multicast
(up to 21 participants per domain, by their participant index)."""

CDR_HEADER = b"\x00\x01\x00\x00"
"""Encapsulation of a little-endian XCDR1 sample (what ROS 2 sends)."""

QUEUE_SIZE = 100
"""Samples a subscription keeps until taken, by default (older ones are dropped)."""

MAX_BLOCKING = duration(milliseconds=100)
"""How long a reliable write may wait for room in the writer's history [ns]."""

_TAKE_BATCH = 64
_ANY_STATE = SampleState.Any | ViewState.Any | InstanceState.Any

_BASE: dict[str, Any] = {
    "bool": bool,
    "byte": idl.uint8,
    "char": idl.uint8,
    "int8": idl.int8,
    "int16": idl.int16,
    "int32": idl.int32,
    "int64": idl.int64,
    "uint8": idl.uint8,
    "uint16": idl.uint16,
    "uint32": idl.uint32,
    "uint64": idl.uint64,
    "float32": idl.float32,
    "float64": idl.float64,
    "string": str,
}
"""ROS 2 base types -> cyclonedds IDL types (``byte`` is an octet, ``char`` a uint8)."""

_NUMPY: dict[str, Any] = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "int8": np.int8,
    "int16": np.int16,
    "int32": np.int32,
    "int64": np.int64,
    "uint8": np.uint8,
    "uint16": np.uint16,
    "uint32": np.uint32,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}
"""Base types -> the numpy element type rosbags uses for their arrays and sequences."""

_ARRIVALS = threading.Condition()
"""Notified whenever any subscription receives a sample (:meth:`Bus.wait`)."""

_IN_CALLBACK = threading.local()
"""``active`` is true on a thread running a subscription's delivery."""


# ----------------------------------------------------------------------------- types


def dds_typename(msgtype: str) -> str:
    """The DDS type name ROS 2 gives ``msgtype`` (``pkg/msg/Name`` -> ``pkg::msg::dds_::Name_``).

    Raises:
        GocError: Not a ``pkg/msg/Name`` (or ``pkg/srv/Name``) type name.
    """
    parts = msgtype.split("/")
    if len(parts) != 3 or not all(parts):
        raise GocError(f"message type {msgtype!r} is not of the form pkg/msg/Name")
    pkg, kind, name = parts
    return f"{pkg}::{kind}::dds_::{name}_"


def _known(msgtype: str) -> None:
    """Raise a GocError if the typestore does not know ``msgtype``."""
    if msgtype not in TYPESTORE.fielddefs:
        raise GocError(
            f"message type {msgtype!r} unknown to the typestore "
            f"({len(TYPESTORE.fielddefs)} types, e.g. sensor_msgs/msg/Image)"
        )


def _fields(msgtype: str) -> list[tuple[str, Any]]:
    """``msgtype``'s fields as ``(python name, rosbags field description)`` (no constants)."""
    _known(msgtype)
    return list(TYPESTORE.get_msgdef(msgtype).fields)


def _base_type(name: str, bound: int, msgtype: str) -> Any:
    """The IDL type of a base type (``bound``: a bounded string's length, 0 = unbounded)."""
    if name not in _BASE:
        raise GocError(f"{msgtype}: base type {name!r} not supported; valid: {choices(_BASE)}")
    if name == "string" and bound:
        # cyclonedds' IDL types are indexed through an untyped __class_getitem__
        return idl.bounded_str[bound]  # type: ignore[misc]
    return _BASE[name]


def _element_type(desc: Any, msgtype: str) -> Any:
    """The IDL type of a scalar field description (``(BASE, (name, bound))`` or ``(NAME, t)``)."""
    kind, rest = desc
    if kind == Nodetype.NAME:
        return idl_type(rest)
    return _base_type(rest[0], rest[1], msgtype)


def _field_type(desc: Any, msgtype: str) -> Any:
    """The IDL type of one field description of rosbags' ``fielddefs``."""
    kind, rest = desc
    if kind in (Nodetype.BASE, Nodetype.NAME):
        return _element_type(desc, msgtype)
    inner, size = rest
    element = _element_type(inner, msgtype)
    if kind == Nodetype.ARRAY:
        return idl.array[element, size]  # type: ignore[misc]  # (see _base_type)
    return idl.sequence[element, size] if size else idl.sequence[element]  # type: ignore[misc]


@functools.cache
def idl_type(msgtype: str) -> type[IdlStruct]:
    """The cyclonedds ``IdlStruct`` of a ROS 2 message type (built once, then cached).

    Built recursively from the typestore's field definitions, with ROS 2's DDS type name
    (``sensor_msgs/msg/Image`` -> ``sensor_msgs::msg::dds_::Image_``); its CDR is the
    bytes rosbags' ``serialize_cdr`` writes. Field names are rosbags' (a Python keyword
    gets a trailing ``_``; the name is not on the wire).

    Args:
        msgtype: A type the typestore knows (``sensor_msgs/msg/Image``).

    Raises:
        GocError: An unknown type, or one with a base type DDS cannot carry here
            (``float128``, ``wstring``).
    """
    fields = {name: _field_type(desc, msgtype) for name, desc in _fields(msgtype)}
    typename = dds_typename(msgtype)
    return make_idl_struct(typename.rsplit("::", 1)[1], typename, fields)


# ------------------------------------------------------------------------ conversion


def encode(message: Any) -> bytes:
    """A rosbags message's CDR bytes (header included), padded to a multiple of 4 bytes."""
    raw = bytes(TYPESTORE.serialize_cdr(message, message.__msgtype__))
    return raw + b"\0" * (-len(raw) % 4)


def decode(raw: bytes | memoryview, msgtype: str) -> Any:
    """A rosbags ``msgtype`` message from its CDR bytes (header included)."""
    return TYPESTORE.deserialize_cdr(raw, msgtype)


def _to_idl_value(value: Any, desc: Any) -> Any:
    """A rosbags field value as its IDL field value."""
    kind, rest = desc
    if kind == Nodetype.NAME:
        return to_idl(value)
    if kind == Nodetype.BASE:
        return value
    (inner_kind, inner), _ = rest
    if inner_kind == Nodetype.NAME:
        return [to_idl(v) for v in value]
    if inner[0] in ("uint8", "byte", "char"):
        data = np.asarray(value, dtype=np.uint8).tobytes()
        return bytearray(data) if kind == Nodetype.ARRAY else data
    if inner[0] == "string":
        return list(value)
    return np.asarray(value).tolist()


def _from_idl_value(value: Any, desc: Any) -> Any:
    """An IDL field value as its rosbags field value (numpy arrays for base-type arrays)."""
    kind, rest = desc
    if kind == Nodetype.NAME:
        return from_idl(value, rest)
    if kind == Nodetype.BASE:
        return value
    (inner_kind, inner), _ = rest
    if inner_kind == Nodetype.NAME:
        return [from_idl(v, inner) for v in value]
    if inner[0] == "string":
        return list(value)
    dtype = _NUMPY[inner[0]]
    if isinstance(value, bytes | bytearray):
        return np.frombuffer(bytes(value), dtype=dtype).copy()
    return np.asarray(value, dtype=dtype)


def to_idl(message: Any) -> IdlStruct:
    """A rosbags message as an instance of its :func:`idl_type`, copied field by field."""
    msgtype = message.__msgtype__
    values = {n: _to_idl_value(getattr(message, n), d) for n, d in _fields(msgtype)}
    return idl_type(msgtype)(**values)


def from_idl(sample: IdlStruct, msgtype: str) -> Any:
    """An instance of ``idl_type(msgtype)`` as a rosbags message, copied field by field."""
    values = {n: _from_idl_value(getattr(sample, n), d) for n, d in _fields(msgtype)}
    return TYPESTORE.types[msgtype](**values)


def _check_type(message: Any, msgtype: str, topic: str) -> None:
    """Raise a GocError if ``message`` is not a rosbags ``msgtype``."""
    actual = getattr(message, "__msgtype__", type(message).__name__)
    if actual != msgtype:
        raise GocError(f"topic {topic!r} carries {msgtype}, got a {actual}")


# ------------------------------------------------------------------------------- qos


def qos_of(name: str) -> Qos:
    """The DDS QoS of a profile in :data:`QOS` (XCDR1 data representation, as ROS 2).

    Raises:
        ConfigError: An unknown profile name (the message lists the valid ones).
    """
    xcdr1 = Policy.DataRepresentation(use_cdrv0_representation=True)
    reliable = Policy.Reliability.Reliable(max_blocking_time=MAX_BLOCKING)
    if name == "sensor":
        policies = [Policy.Reliability.BestEffort, Policy.History.KeepLast(5)]
        return Qos(*policies, Policy.Durability.Volatile, xcdr1)
    if name == "reliable":
        return Qos(reliable, Policy.History.KeepLast(10), Policy.Durability.Volatile, xcdr1)
    if name == "latched":
        policies = [reliable, Policy.History.KeepLast(1)]
        return Qos(*policies, Policy.Durability.TransientLocal, xcdr1)
    raise ConfigError(f"unknown qos {name!r}; valid: {choices(QOS)}")


# ------------------------------------------------------------------------- endpoints


@dataclass
class Publisher:
    """One DDS writer of a topic (from :meth:`Bus.publisher`).

    Attributes:
        topic: The ROS topic (``/camera/color/image_raw``).
        msgtype: Its ROS type (``sensor_msgs/msg/Image``).
        qos: Its profile name (:data:`QOS`).
        writer: The cyclonedds writer.
        published: Samples written so far.
        closed: Whether its bus is closed.
    """

    topic: str
    msgtype: str
    qos: str
    writer: DataWriter
    published: int = 0
    closed: bool = False

    def publish(self, message: Any) -> None:
        """Write one message.

        Args:
            message: A rosbags instance of :attr:`msgtype`.

        Raises:
            GocError: A message of another type, a closed bus, or the write failed.
        """
        if self.closed:
            raise GocError(f"publishing on {self.topic!r}: its DDS bus is closed")
        _check_type(message, self.msgtype, self.topic)
        ret = _clayer.ddspy_write(self.writer._ref, encode(message))
        if ret < 0:
            raise GocError(f"publishing on {self.topic!r} failed: DDS return code {ret}")
        self.published += 1

    @property
    def matched(self) -> int:
        """How many remote readers this writer is matched with."""
        if self.closed:
            return 0
        return int(self.writer.get_publication_matched_status().current_count)


class Subscription:
    """One DDS reader of a topic (from :meth:`Bus.subscribe`).

    Samples are taken from the reader as they arrive (on Cyclone's delivery thread),
    decoded to rosbags messages, stamped with ``time.monotonic_ns()`` and queued until
    :meth:`take`.

    Attributes:
        topic: The ROS topic.
        msgtype: Its ROS type.
        qos: Its profile name (:data:`QOS`).
        reader: The cyclonedds reader (``None`` until created).
    """

    def __init__(
        self,
        topic: str,
        msgtype: str,
        qos: str,
        callback: Callable[[Any, int], None] | None = None,
        queue_size: int = QUEUE_SIZE,
    ) -> None:
        """A subscription not yet attached to a reader.

        Args:
            topic: The ROS topic.
            msgtype: Its ROS type.
            qos: Its profile name.
            callback: ``callback(message, received_ns)`` per sample, on the receiving thread.
            queue_size: Samples kept for :meth:`take` (older ones are dropped).
        """
        self.topic = topic
        self.msgtype = msgtype
        self.qos = qos
        self.reader: DataReader | None = None
        self._callback = callback
        self._lock = threading.Lock()
        self._queue_size = max(1, int(queue_size))
        self._queue: deque[tuple[Any, int]] = deque(maxlen=self._queue_size)
        self._received = 0
        self._undecodable = 0
        self._dropped = 0
        self._dds_lost = 0

    def attach(self, reader: DataReader) -> None:
        """Start delivering ``reader``'s samples here (and take what it holds already)."""
        self.reader = reader
        reader.set_listener(Listener(on_data_available=lambda _reader: self._deliver()))
        self._deliver()

    def detach(self) -> DataReader | None:
        """Stop delivering (its bus closes); keeps the counts. Returns the reader."""
        reader = self.reader
        if reader is not None:
            self._dds_lost = self._reader_lost(reader)
        self.reader = None
        return reader

    def _deliver(self) -> None:
        """Take every sample the reader holds, decode it and queue it (delivery thread)."""
        reader = self.reader
        if reader is None:
            return
        outer = getattr(_IN_CALLBACK, "active", False)
        _IN_CALLBACK.active = True
        try:
            with self._lock:
                taken = _take_raw(reader)
                now = time.monotonic_ns()
                messages = [self._decode(raw) for raw in taken]
                arrived = [(m, now) for m in messages if m is not None]
                self._dropped += max(0, len(self._queue) + len(arrived) - self._queue_size)
                self._queue.extend(arrived)
                self._received += len(arrived)
            if arrived:
                with _ARRIVALS:
                    _ARRIVALS.notify_all()
                self._run_callback(arrived)
        finally:
            _IN_CALLBACK.active = outer

    def _decode(self, raw: bytes) -> Any:
        """A received sample as a rosbags message, or None (counted) if it does not decode."""
        try:
            return decode(raw, self.msgtype)
        except Exception:  # a foreign writer's bad sample must not stop delivery
            self._undecodable += 1
            _LOG.warning("undecodable %s sample on %s", self.msgtype, self.topic, exc_info=True)
            return None

    def _run_callback(self, arrived: list[tuple[Any, int]]) -> None:
        """Run the user callback per sample; log (do not raise) its errors."""
        if self._callback is None:
            return
        for message, received_ns in arrived:
            try:
                self._callback(message, received_ns)
            except Exception:  # raising into Cyclone's thread would be lost
                _LOG.exception("callback of subscription %s failed", self.topic)

    def take(self) -> list[tuple[Any, int]]:
        """Every sample received since the last take, oldest first.

        Returns:
            ``(message, received_ns)`` pairs: the rosbags message and when it reached this
            process, ``time.monotonic_ns()`` [ns].
        """
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
        return out

    @property
    def pending(self) -> bool:
        """Whether a sample not yet taken is queued."""
        return bool(self._queue)

    @property
    def received(self) -> int:
        """Samples received (and decoded) so far."""
        return self._received

    @property
    def lost(self) -> int:
        """Samples the DDS reports lost or rejected, plus those that did not decode."""
        reader = self.reader
        dds_lost = self._dds_lost if reader is None else self._reader_lost(reader)
        return dds_lost + self._undecodable

    @staticmethod
    def _reader_lost(reader: DataReader) -> int:
        """The reader's lost plus rejected sample counts."""
        lost = reader.get_sample_lost_status().total_count
        return int(lost) + int(reader.get_sample_rejected_status().total_count)

    @property
    def dropped(self) -> int:
        """Samples received but dropped, oldest first, from a full queue (not taken in time)."""
        return self._dropped

    @property
    def matched(self) -> int:
        """How many remote writers this reader is matched with."""
        if self.reader is None:
            return 0
        return int(self.reader.get_subscription_matched_status().current_count)


def _take_raw(reader: DataReader) -> list[bytes]:
    """Take every valid sample ``reader`` holds, as CDR bytes."""
    out: list[bytes] = []
    while True:
        batch = _clayer.ddspy_take(reader._ref, _ANY_STATE, _TAKE_BATCH)
        if isinstance(batch, int):
            if batch < 0 and not out:
                _LOG.debug("take on a deleted reader: DDS return code %d", batch)
            return out
        out.extend(data for data, info in batch if info.valid_data)
        if len(batch) < _TAKE_BATCH:
            return out


# ---------------------------------------------------------------------------- domains


class _Domains:
    """The process's explicitly configured Cyclone domains, shared by the buses on them.

    Cyclone holds one instance of a domain per process; deleting it deletes every
    participant in it, so it is deleted when the last bus on it closes.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._open: dict[int, tuple[Domain | None, bool, int]] = {}

    def acquire(self, domain_id: int, loopback: bool) -> None:
        """Open (or share) ``domain_id`` with the loopback or default configuration.

        Raises:
            ConfigError: The domain is open in this process with the other configuration.
        """
        with self._lock:
            if domain_id in self._open:
                domain, was_loopback, users = self._open[domain_id]
                if was_loopback != loopback:
                    raise ConfigError(
                        f"DDS domain {domain_id} is open in this process with "
                        f"loopback={was_loopback}; a bus with loopback={loopback} cannot join it"
                    )
                self._open[domain_id] = (domain, loopback, users + 1)
                return
            self._open[domain_id] = (_create_domain(domain_id, loopback), loopback, 1)

    def release(self, domain_id: int) -> None:
        """One bus on ``domain_id`` closed; delete the domain after the last."""
        with self._lock:
            domain, loopback, users = self._open.pop(domain_id)
            if users > 1:
                self._open[domain_id] = (domain, loopback, users - 1)
            elif domain is not None:
                _delete_entity(domain)


_DOMAINS = _Domains()


def _create_domain(domain_id: int, loopback: bool) -> Domain | None:
    """A Cyclone domain with the loopback configuration, or None for Cyclone's own.

    Without loopback, the participant creates its domain from ``CYCLONEDDS_URI`` (if set)
    or Cyclone's defaults.
    """
    if not loopback:
        return None
    try:
        return Domain(domain_id, config=LOOPBACK_CONFIG)
    except DDSException as exc:
        raise GocError(f"cannot create DDS domain {domain_id} on loopback: {exc}") from exc


def _delete_entity(entity: Entity) -> None:
    """Delete a DDS entity (and its children) now, not at garbage collection."""
    ref = entity._ref
    if Entity._entities.pop(ref, None) is not None:
        entity._delete(ref)


def check_domain_id(domain_id: int) -> int:
    """``domain_id`` if ROS 2 allows it.

    Raises:
        ConfigError: Not an integer in 0..232.
    """
    if isinstance(domain_id, bool) or not isinstance(domain_id, int) or domain_id not in DOMAIN_IDS:
        raise ConfigError(
            f"DDS domain id {domain_id!r} invalid; valid: an integer in "
            f"{DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1} (ROS_DOMAIN_ID)"
        )
    return domain_id


# -------------------------------------------------------------------------------- bus


class Bus:
    """One DDS participant speaking ROS 2's topics, types and QoS.

    Args:
        domain_id: The DDS domain (``ROS_DOMAIN_ID``), 0..232.
        loopback: This machine only: Cyclone on the loopback interface with unicast
            discovery to 127.0.0.1 and no multicast (:data:`LOOPBACK_CONFIG`). Otherwise
            Cyclone's defaults, or the configuration ``CYCLONEDDS_URI`` names. Buses of one
            process on one domain share Cyclone's domain and so its configuration: they
            must agree on ``loopback``.

    Raises:
        ConfigError: A bad domain id, or ``loopback`` disagreeing with another bus of this
            process on the same domain.
    """

    def __init__(self, domain_id: int = 0, loopback: bool = False) -> None:
        self.domain_id = check_domain_id(domain_id)
        self.loopback = bool(loopback)
        _DOMAINS.acquire(self.domain_id, self.loopback)
        try:
            self._participant: DomainParticipant | None = DomainParticipant(self.domain_id)
        except DDSException as exc:
            _DOMAINS.release(self.domain_id)
            uri = os.environ.get("CYCLONEDDS_URI", "")
            where = f" (CYCLONEDDS_URI={uri!r})" if uri and not loopback else ""
            raise GocError(f"cannot join DDS domain {domain_id}{where}: {exc}") from exc
        self._lock = threading.Lock()
        self._topics: dict[str, tuple[str, Topic]] = {}
        self._publishers: dict[str, Publisher] = {}
        self._subscriptions: list[Subscription] = []

    # -- endpoints

    @property
    def participant(self) -> DomainParticipant:
        """The DDS participant (for what the bus does not wrap: discovery's built-in topics).

        Raises:
            GocError: The bus is closed.
        """
        return self._participant_or_raise()

    def _participant_or_raise(self) -> DomainParticipant:
        """The participant, or a GocError if the bus is closed."""
        if self._participant is None:
            raise GocError(f"DDS bus on domain {self.domain_id} is closed")
        return self._participant

    def _topic(self, topic: str, msgtype: str) -> Topic:
        """The DDS topic of ``topic`` (one per name on this bus; its type fixed)."""
        participant = self._participant_or_raise()
        name = dds_name(topic)
        if name in self._topics:
            known, existing = self._topics[name]
            if known != msgtype:
                raise GocError(f"topic {topic!r} is a {known} on this bus, not {msgtype}")
            return existing
        made = Topic(participant, name, idl_type(msgtype))
        self._topics[name] = (msgtype, made)
        return made

    def publisher(self, topic: str, msgtype: str, qos: str = "reliable") -> Publisher:
        """The writer of ``topic`` (created once; asked again, the same one).

        Args:
            topic: The ROS topic (``/tf``).
            msgtype: Its ROS type (``tf2_msgs/msg/TFMessage``).
            qos: A profile of :data:`QOS`.

        Raises:
            ConfigError: An unknown qos.
            GocError: An unknown type, a closed bus, or ``topic`` already published here
                with another type or qos.
        """
        profile = qos_of(qos)
        with self._lock:
            if topic in self._publishers:
                return _same_publisher(self._publishers[topic], msgtype, qos)
            writer = DataWriter(self._participant_or_raise(), self._topic(topic, msgtype), profile)
            made = Publisher(topic, msgtype, qos, writer)
            self._publishers[topic] = made
            return made

    def subscribe(
        self,
        topic: str,
        msgtype: str,
        qos: str = "sensor",
        callback: Callable[[Any, int], None] | None = None,
        *,
        queue_size: int = QUEUE_SIZE,
    ) -> Subscription:
        """A new reader of ``topic``.

        Args:
            topic: The ROS topic.
            msgtype: Its ROS type.
            qos: A profile of :data:`QOS`.
            callback: ``callback(message, received_ns)`` per sample, on the receiving
                (Cyclone's) thread; keep it short, never close the bus from it.
            queue_size: Samples kept until :meth:`Subscription.take` (older ones are
                dropped and counted in :attr:`Subscription.dropped`).

        Raises:
            ConfigError: An unknown qos.
            GocError: An unknown type, a closed bus, or ``topic`` already on this bus
                with another type.
        """
        profile = qos_of(qos)
        with self._lock:
            dds_topic = self._topic(topic, msgtype)
            subscription = Subscription(topic, msgtype, qos, callback, queue_size)
            subscription.attach(DataReader(self._participant_or_raise(), dds_topic, profile))
            self._subscriptions.append(subscription)
            return subscription

    # -- queries

    def wait(self, subscriptions: Iterable[Subscription], timeout_s: float) -> bool:
        """Block until one of ``subscriptions`` has a sample not yet taken.

        Args:
            subscriptions: Subscriptions (of any bus).
            timeout_s: The longest wait [s].

        Returns:
            True as soon as one has a sample; False after the timeout.
        """
        return wait(subscriptions, timeout_s)

    def matched(self, topic: str) -> int:
        """How many remote endpoints this bus's endpoints of ``topic`` are matched with.

        Summed over this bus's writer and readers of ``topic``; 0 if it has none. Another
        bus of this process counts; so does this bus's own reader for its writer (and the
        other way round) when it both publishes and subscribes ``topic``.
        """
        count = 0
        if topic in self._publishers:
            count += self._publishers[topic].matched
        return count + sum(s.matched for s in self._subscriptions if s.topic == topic)

    # -- lifetime

    def close(self) -> None:
        """Delete the participant and everything in it (idempotent).

        Raises:
            GocError: Called from a subscription's callback (it would deadlock).
        """
        if getattr(_IN_CALLBACK, "active", False):
            raise GocError("Bus.close() called from a subscription callback; close it elsewhere")
        with self._lock:
            participant, self._participant = self._participant, None
            if participant is None:
                return
            children: list[Entity] = [t for _, t in self._topics.values()]
            for pub in self._publishers.values():
                pub.closed = True
                children.append(pub.writer)
            for sub in self._subscriptions:
                reader = sub.detach()
                children += [reader] if reader is not None else []
        _delete_entity(participant)
        for child in children:
            Entity._entities.pop(child._ref, None)
        _DOMAINS.release(self.domain_id)

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` ran."""
        return self._participant is None

    def __enter__(self) -> Bus:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __del__(self) -> None:
        if getattr(self, "_participant", None) is not None:
            with contextlib.suppress(Exception):  # at interpreter exit, or on Cyclone's thread
                self.close()


def _same_publisher(existing: Publisher, msgtype: str, qos: str) -> Publisher:
    """``existing`` if it is ``msgtype`` with ``qos``, else a GocError naming both."""
    if (existing.msgtype, existing.qos) != (msgtype, qos):
        raise GocError(
            f"topic {existing.topic!r} is published here as {existing.msgtype} ({existing.qos}); "
            f"asked for {msgtype} ({qos})"
        )
    return existing


def wait(subscriptions: Iterable[Subscription], timeout_s: float) -> bool:
    """Block until one of ``subscriptions`` has a sample not yet taken, or a timeout.

    Args:
        subscriptions: Subscriptions (of any bus).
        timeout_s: The longest wait [s].

    Returns:
        True as soon as one has a sample; False after the timeout.
    """
    subs = list(subscriptions)
    deadline = time.monotonic() + max(0.0, float(timeout_s))
    with _ARRIVALS:
        while not any(s.pending for s in subs):
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            _ARRIVALS.wait(left)
        return True

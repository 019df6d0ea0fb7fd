"""A live session as a ROS 2 bag (``env.record``): what came off the wire and what went out.

A rosbag2 directory (MCAP storage, zstd-compressed chunks, rosbags' ``Writer`` as
:mod:`goc_bag.writer` writes it) of every message received, under its ROS topic and type
as on the wire, logged at its receive time, and of every command published, logged at its
publish time (both on the wall clock [ns], whatever the stamps' epoch). :meth:`SessionBag.
close` adds the scene metadata (``/goc/scene``, ``std_msgs/String`` JSON: task, agents,
margins, goal slack, cameras, objects, tool rotations) so that ``goc run perception=replay
replay.path=<dir> replay.profile=... replay.arm=...`` replays the session. The bag is
written into a hidden sibling of its path and renamed into place when it closes
(:class:`goc_bag.writer.Staging`): nothing half-written is ever at the path.
"""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path
from typing import Any

from goc_bag import messages as msg
from goc_bag.writer import FORMAT, LATCHED, Staging
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

from goc_framework.errors import ConfigError


class SessionBag:
    """Writes a session's messages into a rosbag2 directory (see the module docstring).

    Args:
        path: The recording to write (must not exist).
        scene_topic: Where the scene metadata goes.

    Raises:
        ConfigError: ``path`` exists.
    """

    def __init__(self, path: Path, scene_topic: str = "/goc/scene") -> None:
        if path.exists():
            raise ConfigError(f"env.record={path} exists; remove it or name another path")
        self.path, self.scene_topic = path, scene_topic
        self.staging = Staging(path)
        try:
            self.writer = Writer(self.staging.bag, version=8, storage_plugin=StoragePlugin.MCAP)
            self.writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            self.writer.open()
        except BaseException:
            self.staging.discard()
            raise
        self.offset = time.time_ns() - time.monotonic_ns()
        self.conns: dict[str, Any] = {}
        self.messages = 0
        self.closed = False

    def write(self, topic: str, message: Any, monotonic_ns: int, latched: bool = False) -> None:
        """Log ``message`` on ``topic`` at ``monotonic_ns`` (a receive or publish time).

        Args:
            topic: The ROS topic.
            message: A rosbags message (its ``__msgtype__`` is the connection's type).
            monotonic_ns: ``time.monotonic_ns()`` of its receipt or publication [ns].
            latched: Offer the connection latched (``/tf_static``, the scene).
        """
        if self.closed:
            return
        if topic not in self.conns:
            qos = [LATCHED] if latched else []
            self.conns[topic] = self.writer.add_connection(
                topic, message.__msgtype__, typestore=msg.TYPESTORE, offered_qos_profiles=qos
            )
        self.writer.write(self.conns[topic], self.offset + monotonic_ns, msg.serialize(message))
        self.messages += 1

    def close(self, scene: dict[str, Any] | None) -> dict[str, Any]:
        """Write the scene metadata, finish the bag and move it to its path (idempotent).

        Args:
            scene: The scene metadata (``None``: none, the session never started).

        Returns:
            ``{path, messages, bytes}``.
        """
        if not self.closed:
            try:
                if scene is not None:
                    meta = json.dumps({"format": FORMAT, **scene})
                    self.write(self.scene_topic, msg.string(meta), time.monotonic_ns(), True)
                self.closed = True
                self.writer.close()
            except BaseException:
                self.abort()
                raise
            self.staging.commit()
        size = self.staging.size() if self.path.exists() else 0
        return {"path": str(self.path), "messages": self.messages, "bytes": size}

    def abort(self) -> None:
        """Drop a half-written bag: nothing is left at its path or beside it."""
        self.closed = True
        with contextlib.suppress(Exception):
            self.writer.close()
        self.staging.discard()

"""The scene metadata of a recorded bag, for the configuration (``${goc_bag.recorded:...}``)."""

from __future__ import annotations

import contextlib
import functools
import json
import re
from pathlib import Path
from typing import Any

from goc_framework.errors import GocError

TASK_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,127}")
"""What a bag's recorded task may be: a task's name (``multi_stacking_5x2``), never a path
(a bag's metadata must not make ``goc`` open a file the user did not name)."""
SCALARS = (str, int, float, bool)
"""The recorded values :func:`recorded` hands to the configuration (others fall back)."""


@functools.lru_cache(maxsize=64)
def _read(path: str, topic: str, mtime_ns: int) -> dict[str, Any]:
    """The first JSON message on ``topic`` of the bag at ``path`` (``{}`` without one).

    Raises:
        GocError: The bag cannot be opened, or is corrupt or truncated where the metadata
            lies (the message names the bag and what is wrong).
    """
    from goc_bag.reader import _open

    reader = _open(Path(path))
    try:
        return _first_json(reader, path, topic)
    except GocError:
        raise
    except Exception as exc:  # rosbags and zstd raise many types for corrupt data
        raise GocError(
            f"{path}: scene metadata on {topic} unreadable: corrupt or truncated bag ({exc})"
        ) from None
    finally:
        with contextlib.suppress(Exception):
            reader.close()


def _first_json(reader: Any, path: str, topic: str) -> dict[str, Any]:
    """The first message on ``topic`` as a JSON object (``{}`` without one or for another value).

    Raises:
        GocError: The topic holds another message type, its first message is not JSON,
            or the bag lists messages on it that cannot be read.
    """
    from goc_bag.messages import STRING, deserialize  # rosbags: imported only when read

    conns = [c for c in reader.connections if c.topic == topic]
    if conns and conns[0].msgtype != STRING:
        raise GocError(
            f"{path}: scene metadata topic {topic} holds {conns[0].msgtype}, not {STRING}"
        )
    for _, _, raw in reader.messages(connections=conns):
        text = deserialize(raw, conns[0].msgtype).data
        try:
            data = json.loads(text)
        except (json.JSONDecodeError, RecursionError) as exc:
            raise GocError(f"{path}: scene metadata on {topic} is not JSON ({exc})") from None
        return data if isinstance(data, dict) else {}
    listed = int(getattr(conns[0], "msgcount", 0) or 0) if conns else 0
    if listed:
        raise GocError(
            f"{path}: corrupt bag: {topic} lists {listed} message(s), none could be read"
        )
    return {}


def scene(path: str | Path, topic: str = "/goc/scene") -> dict[str, Any]:
    """The scene metadata of the bag at ``path`` (``{}`` when it has none).

    Raises:
        GocError: The file is missing or not a readable bag (corrupt, truncated, not MCAP,
            the metadata of another type or not JSON); the message names the bag.
    """
    p = Path(path)
    mtime = p.stat().st_mtime_ns if p.exists() else 0
    return _read(str(p), topic, mtime)


def recorded(key: str, path: str | None, topic: str | None, given: Any, fallback: Any) -> Any:
    """``given`` when set, else the bag's recorded ``key`` (``task``, ``seed``), else ``fallback``.

    Never raises (an exception inside an interpolation reaches the user as a traceback):
    a missing, unreadable or corrupt bag, one without metadata, a recorded value that is
    not a plain value (a string, number or boolean), or a recorded task that is not a
    task's name (:data:`TASK_NAME`: a path is refused) gives ``fallback``, and the replay
    world then reports what is wrong with the bag.
    """
    if given is not None:
        return given
    try:
        meta = scene(path, topic or "/goc/scene") if path else {}
    except Exception:  # documented never to raise: the replay world names the problem
        meta = {}
    value = meta.get(key, fallback)
    if key == "task" and not (isinstance(value, str) and TASK_NAME.fullmatch(value)):
        return fallback  # a bag names a shipped task, never a file: the user gives paths
    return value if isinstance(value, SCALARS) else fallback

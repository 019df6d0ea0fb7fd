"""The scene metadata of a recorded bag, for the configuration (``${goc_bag.recorded:...}``)."""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any

from goc_framework.errors import GocError


@functools.lru_cache(maxsize=64)
def _read(path: str, topic: str, mtime_ns: int) -> dict[str, Any]:
    """The first JSON message on ``topic`` of the bag at ``path`` (``{}`` without one)."""
    from goc_bag.messages import deserialize  # rosbags: imported only when a bag is read
    from goc_bag.reader import _open

    reader = _open(Path(path))
    try:
        conns = [c for c in reader.connections if c.topic == topic]
        for _, _, raw in reader.messages(connections=conns):
            data = json.loads(deserialize(raw, conns[0].msgtype).data)
            return data if isinstance(data, dict) else {}
        return {}
    finally:
        reader.close()


def scene(path: str | Path, topic: str = "/goc/scene") -> dict[str, Any]:
    """The scene metadata of the bag at ``path`` (``{}`` when it has none).

    Raises:
        GocError: The file is missing or not a readable bag.
    """
    p = Path(path)
    mtime = p.stat().st_mtime_ns if p.exists() else 0
    return _read(str(p), topic, mtime)


def recorded(key: str, path: str | None, topic: str, given: Any, fallback: Any) -> Any:
    """``given`` when set, else the bag's recorded ``key`` (``task``, ``seed``), else ``fallback``.

    Never raises (an exception inside an interpolation reaches the user as a traceback):
    a missing or unreadable bag, or one without metadata, gives ``fallback``, and the
    replay world then reports what is wrong with it.
    """
    if given is not None:
        return given
    try:
        meta = scene(path, topic) if path else {}
    except (GocError, OSError):
        meta = {}
    return meta.get(key, fallback)

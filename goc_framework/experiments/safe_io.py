"""Reading the files the tools are given: bounded, regular files only, refusals by name.

`goc report`, `goc graph` and `goc compare` read files that other programs (or people)
wrote. Every such read goes through :func:`read_bytes` / :func:`read_text` /
:func:`load_json`, which

- open only a regular file: a FIFO, a socket, a device (``/dev/zero``) or a directory is
  refused without blocking (the file is opened with ``O_NONBLOCK`` and checked with
  ``fstat`` before anything is read); a symlink is followed, and refused when what it
  points to is not a regular file; a symlink loop is named as such;
- read at most ``limit`` bytes: a larger file is refused, naming its size and the limit;
- (:func:`load_json`) parse JSON no deeper than ``max_depth`` nested arrays and objects and
  with integers of at most :data:`MAX_INT_DIGITS` digits (Python's own limit of converting
  digits to an int).

Every refusal is a :class:`FileReadError` (a :class:`~goc_framework.errors.GocError`) holding
the path and the reason; its message is ``PATH: REASON``.
"""

from __future__ import annotations

import errno
import json
import os
import re
import stat
from pathlib import Path
from typing import Any

from goc_framework.errors import GocError

MAX_INT_DIGITS = 4300
"""The most digits of an integer in JSON the tools read (Python's default int-digit limit)."""
DEFAULT_MAX_DEPTH = 64
"""The deepest nesting of arrays and objects :func:`load_json` parses by default."""
MAX_METRICS_BYTES = 16 << 20
"""The largest ``metrics.json`` a tool reads (a run writes a few KiB)."""
MAX_CYCLES_BYTES = 256 << 20
"""The largest ``cycles.csv`` a tool reads (about a million cycles)."""
MAX_GRAPH_BYTES = 64 << 20
"""The largest ``graph.json`` a tool reads (a task of the largest size writes under 1 MiB)."""
_CHUNK = 1 << 20
"""Bytes read per ``os.read`` call."""
_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
)
_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"?', re.DOTALL)
_BRACKET = re.compile(r"[\[\]{}]")


class FileReadError(GocError):
    """A file a tool will not read (or cannot parse).

    Attributes:
        path: The file.
        reason: Why, without the path (``not a regular file (a FIFO (named pipe))``).
    """

    def __init__(self, path: Path | str, reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"{path}: {reason}")


def size_text(n: int) -> str:
    """``n`` bytes for a message: ``812 bytes``, ``3.0 MiB (3145728 bytes)``."""
    if n < 1024:
        return f"{n} bytes"
    for unit, scale in (("TiB", 1 << 40), ("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit} ({n} bytes)"
    return f"{n} bytes"  # pragma: no cover


def kind(mode: int) -> str:
    """What a file of ``st_mode`` ``mode`` is, for a message (``a FIFO (named pipe)``)."""
    for test, name in _KINDS:
        if test(mode):
            return name
    return "not a regular file"


def _not_regular(path: Path, mode: int) -> FileReadError:
    what = kind(mode)
    if os.path.islink(path):
        target = os.path.realpath(path)
        return FileReadError(path, f"a symlink to {what} ({target}), not a regular file")
    return FileReadError(path, f"not a regular file ({what})")


def _os_reason(exc: OSError) -> str:
    if exc.errno == errno.ELOOP:
        return "a symlink loop (the link points back at itself)"
    if exc.errno == errno.ENOENT:
        return "no such file" if not os.path.islink(exc.filename or "") else "a dangling symlink"
    return f"cannot be read ({exc.strerror or exc})"


def open_regular(path: Path | str) -> int:
    """A read-only descriptor of ``path``, which must be a regular file (never blocks).

    Args:
        path: The file (a symlink is followed).

    Returns:
        The open descriptor (the caller closes it).

    Raises:
        FileReadError: Missing, a symlink loop, unreadable, or not a regular file.
    """
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
        if not stat.S_ISREG(mode):
            raise _not_regular(path, mode)
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise FileReadError(path, _os_reason(exc)) from None
    try:
        mode = os.fstat(fd).st_mode
    except OSError as exc:  # pragma: no cover - fstat of an open descriptor
        os.close(fd)
        raise FileReadError(path, _os_reason(exc)) from None
    if not stat.S_ISREG(mode):  # replaced between the stat and the open
        os.close(fd)
        raise _not_regular(path, mode)
    return fd


def read_bytes(path: Path | str, limit: int, what: str = "file") -> bytes:
    """The content of the regular file ``path``, at most ``limit`` bytes.

    Args:
        path: The file (a symlink is followed to a regular file).
        limit: The most bytes read; a larger file is refused.
        what: What the file is, for the size message (``a run's metrics.json``).

    Raises:
        FileReadError: See :func:`open_regular`; or larger than ``limit``.
    """
    path = Path(path)
    fd = open_regular(path)
    try:
        size = os.fstat(fd).st_size
        if size > limit:
            raise _too_large(path, size, limit, what)
        parts, total = [], 0
        while total <= limit:
            chunk = os.read(fd, min(_CHUNK, limit + 1 - total))
            if not chunk:
                break
            parts.append(chunk)
            total += len(chunk)
    except OSError as exc:
        raise FileReadError(path, _os_reason(exc)) from None
    finally:
        os.close(fd)
    if total > limit:  # it grew while being read
        raise _too_large(path, total, limit, what)
    return b"".join(parts)


def _too_large(path: Path, size: int, limit: int, what: str) -> FileReadError:
    return FileReadError(
        path, f"{size_text(size)}, larger than {size_text(limit)}, the limit of {what}"
    )


def read_text(path: Path | str, limit: int, what: str = "file") -> str:
    """:func:`read_bytes` decoded as UTF-8.

    Raises:
        FileReadError: See :func:`read_bytes`; or not UTF-8 (``not UTF-8 text (...)``).
    """
    data = read_bytes(path, limit, what)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FileReadError(path, f"not UTF-8 text ({exc})") from None


def json_depth(text: str) -> int:
    """The deepest nesting of arrays and objects in JSON ``text`` (strings skipped)."""
    depth = deepest = 0
    for m in _BRACKET.finditer(_STRING.sub("", text)):
        if m.group() in "[{":
            depth += 1
            deepest = max(deepest, depth)
        else:
            depth -= 1
    return deepest


def _bounded_int(digits: str) -> int:
    count = len(digits.lstrip("-"))
    if count > MAX_INT_DIGITS:
        raise ValueError(f"an integer of {count} digits (the limit is {MAX_INT_DIGITS})")
    return int(digits)


def parse_json(text: str, max_depth: int = DEFAULT_MAX_DEPTH, **kwargs: Any) -> Any:
    """``json.loads(text)``, refusing nesting deeper than ``max_depth`` and huge integers.

    Args:
        text: The JSON text.
        max_depth: The deepest nesting of arrays and objects accepted.
        **kwargs: More arguments of :func:`json.loads` (``object_pairs_hook``, ...).

    Raises:
        ValueError: Not JSON (``json.JSONDecodeError``), nested too deep or an integer of
            more than :data:`MAX_INT_DIGITS` digits (the message says which).
    """
    depth = json_depth(text)
    if depth > max_depth:
        raise ValueError(f"nested {depth} levels deep, deeper than the limit of {max_depth}")
    kwargs.setdefault("parse_int", _bounded_int)
    try:
        return json.loads(text, **kwargs)
    except RecursionError:  # pragma: no cover - the depth check comes first
        raise ValueError(f"nested too deep (more than {max_depth} levels)") from None


def load_json(
    path: Path | str, limit: int, max_depth: int = DEFAULT_MAX_DEPTH, what: str = "file"
) -> Any:
    """The JSON value of the regular file ``path`` (see :func:`read_text`, :func:`parse_json`).

    Raises:
        FileReadError: Unreadable (:func:`read_text`), or not JSON (``not JSON (...)``: not
            valid, nested deeper than ``max_depth``, or an integer of too many digits).
    """
    text = read_text(path, limit, what)
    try:
        return parse_json(text, max_depth)
    except ValueError as exc:
        raise FileReadError(path, f"not JSON ({exc})") from None

"""Recording every subproblem a run solves, to re-solve the identical instances later.

``goc run record_problems=true`` wraps each slot's backend in a recorder; the run writes
:data:`FILE_NAME` (``problems.npz``) into its run directory and ``goc compare`` loads it.
The file is one ``.npz`` archive, written and read with ``allow_pickle=False``, so loading
it never runs code. Its members are exactly:

- ``manifest``: a ``uint8`` array holding UTF-8 JSON, ``{"format": "goc-problems",
  "version": 2, "meta": {...}, "instances": {SLOT: [ENTRY, ...]}}`` with one list per slot
  (waypoint, timing, horizon) in solve order and ``ENTRY = {"problem": MANIFEST, "arrays":
  {KEY: SPAN, ...}, "start": SPAN or null}``. ``MANIFEST`` is
  :func:`~goc_framework.experiments.problem_codec.encode`'s plain data, whose references
  ``{"array": KEY}`` name the arrays of ``arrays``; ``start`` is the initial point ``w0`` a
  waypoint solve was given (``null`` for the other slots);
- ``float64``, ``int64``, ``bool``: 1-D pools holding every array of that dtype, each
  array where its ``SPAN = {"dtype": NAME, "at": OFFSET, "shape": [...]}`` says (C order).
  The spans tile each pool exactly (one member per dtype keeps the file small).

:func:`load_problems` refuses anything else with a :class:`~goc_framework.errors.GocError`
that names the file, the instance and the field: an old pickle file (``problems.pkl.gz``),
a corrupt archive, an object array, an unknown version, type tag or constraint type, a
missing, extra, overlapping or ill-shaped array; and, before anything is inflated, a file
that is not a regular file (a FIFO is refused without blocking), members that inflate to
more than :data:`MAX_INFLATED_BYTES` together (a zip bomb), a member whose ``.npy`` header
claims more data than the member holds.
"""

from __future__ import annotations

import copy
import io
import json
import math
import os
import struct
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from goc_framework.errors import GocError
from goc_framework.experiments.problem_codec import F8, ProblemCodecError, decode, encode
from goc_framework.experiments.safe_io import FileReadError, open_regular, size_text
from goc_framework.planning.slots import (
    HorizonSolution,
    HorizonSolver,
    SolveLimits,
    TimingSolution,
    TimingSolver,
    WaypointSolution,
    WaypointSolver,
)

FORMAT = "goc-problems"
"""The manifest's ``format``."""
VERSION = 2
"""The file version written and read (version 1 was the pickle ``problems.pkl.gz``)."""
FILE_NAME = "problems.npz"
"""The name a run gives the file in its run directory."""
MANIFEST = "manifest"
"""The member holding the JSON manifest."""
SLOTS = ("waypoint", "timing", "horizon")

POOLS = ("float64", "int64", "bool")
"""The array members, by dtype name."""
_ZIP_MAGIC, _GZIP_MAGIC = b"PK\x03\x04", b"\x1f\x8b"
_READ_ERRORS = (OSError, EOFError, ValueError, struct.error, zipfile.BadZipFile, zlib.error)
"""What reading a damaged archive raises (``ValueError`` also for object arrays)."""
MAX_INFLATED_BYTES = 1 << 30
"""The most bytes the members of a problems file may inflate to, together (1 GiB)."""
_MAX_NPY_HEADER = 10000
"""The longest ``.npy`` header read (numpy's own ``max_header_size``)."""
_NPY_MAGIC = b"\x93NUMPY"
_NPY_HEADERS = {
    (1, 0): ("<H", np.lib.format.read_array_header_1_0),
    (2, 0): ("<I", np.lib.format.read_array_header_2_0),
}
"""``.npy`` version -> the format of its header length and numpy's reader of the header."""
_CHUNK = 1 << 20
"""Bytes inflated per read of a member."""

Instance = tuple[Any, Any]
"""``(problem, start)``: ``start`` is the waypoint solve's ``w0``, else ``None``."""


class ProblemRecorder:
    """Collects ``(problem, initial point)`` per slot, in the order they were solved."""

    def __init__(self) -> None:
        self.instances: dict[str, list[Instance]] = {s: [] for s in SLOTS}

    def wrap(self, slot: str, solver: Any) -> Any:
        """A solver of the same slot that records each problem before delegating."""
        wrappers = {"waypoint": _Waypoint, "timing": _Timing, "horizon": _Horizon}
        return wrappers[slot](solver, self.instances[slot])

    def save(self, path: Path, meta: dict[str, Any] | None = None) -> None:
        """Write the recorded instances to ``path`` (``.npz``, see the module docstring).

        Args:
            path: The file to write (the run names it :data:`FILE_NAME`).
            meta: Plain data about the run (JSON-ready), e.g. ``{"task": name}``.

        Raises:
            ProblemCodecError: A problem cannot be encoded (see
                :func:`~goc_framework.experiments.problem_codec.encode`).
        """
        manifest, arrays = encode_instances(self.instances, meta or {})
        text = json.dumps(manifest, allow_nan=False, separators=(",", ":"))
        arrays[MANIFEST] = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
        with Path(path).open("wb") as f:  # every array numeric (encode makes them so)
            # numpy's stub: a ** mapping could also fill savez_compressed's allow_pickle flag
            np.savez_compressed(f, **arrays)  # type: ignore[arg-type]


def encode_instances(
    instances: dict[str, list[Instance]], meta: dict[str, Any]
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The file's manifest and its pool members for recorded instances.

    Args:
        instances: Per slot, ``(problem, start)`` in solve order.
        meta: Plain data about the run.

    Returns:
        ``(manifest, pools)`` as in the module docstring.
    """
    pools = _Pools()
    entries: dict[str, list[dict[str, Any]]] = {}
    for slot in SLOTS:
        entries[slot] = []
        for problem, start in instances.get(slot, []):
            manifest, parts = encode(problem)
            spans = {key: pools.add(arr) for key, arr in parts.items()}
            w0 = None if start is None else pools.add(np.array(start, dtype=float))
            entries[slot].append({"problem": manifest, "arrays": spans, "start": w0})
    manifest = {"format": FORMAT, "version": VERSION, "meta": meta, "instances": entries}
    return manifest, pools.members()


class _Pools:
    """Arrays packed into one 1-D pool per dtype, each at a span."""

    def __init__(self) -> None:
        self._parts: dict[str, list[np.ndarray]] = {name: [] for name in POOLS}
        self._size = dict.fromkeys(POOLS, 0)

    def add(self, arr: np.ndarray) -> dict[str, Any]:
        """Append ``arr`` to its dtype's pool and return its span."""
        name = str(arr.dtype)
        if name not in self._parts:
            raise GocError(f"cannot record an array of dtype {name}")
        flat = np.ascontiguousarray(arr).ravel()
        span = {"dtype": name, "at": self._size[name], "shape": [int(n) for n in arr.shape]}
        self._parts[name].append(flat)
        self._size[name] += flat.size
        return span

    def members(self) -> dict[str, np.ndarray]:
        """The pools, by dtype name."""
        return {
            name: np.concatenate(parts) if parts else np.zeros(0, dtype=name)
            for name, parts in self._parts.items()
        }


@dataclass
class RecordedProblems:
    """A loaded problems file.

    Attributes:
        path: The file.
        meta: Plain data about the run.
        instances: Per slot, ``(problem, start)`` in solve order.
    """

    path: Path
    meta: dict[str, Any]
    instances: dict[str, list[Instance]]

    def slot(self, slot: str) -> list[Instance]:
        """The instances of one slot.

        Raises:
            GocError: The file holds none for ``slot``.
        """
        found = self.instances.get(slot, [])
        if not found:
            raise GocError(
                f"{self.path}: no {slot} instances recorded (the run solved no {slot} problem)"
            )
        return found


def load_problems(path: Path) -> RecordedProblems:
    """Read a file written by :meth:`ProblemRecorder.save`, checking all of it.

    Nothing in the file is unpickled: arrays are read with ``allow_pickle=False`` and the
    problems rebuilt by :func:`~goc_framework.experiments.problem_codec.decode`.

    Raises:
        GocError: The file is missing, empty, corrupt, an old pickle file, or not a valid
            problems file; the message names the file and, where one is at fault, the
            instance and its field.
    """
    path = Path(path)
    members = _read_members(path)
    manifest = _read_manifest(path, members.pop(MANIFEST, None))
    pools = _check_pools(path, members)
    spans = _SpanCheck(path, pools)
    entries = manifest["instances"]
    instances = {
        slot: [
            _decode_instance(path, slot, i, entry, spans) for i, entry in enumerate(entries[slot])
        ]
        for slot in SLOTS
    }
    spans.check_tiled()
    return RecordedProblems(path=path, meta=manifest["meta"], instances=instances)


def _read_members(path: Path) -> dict[str, np.ndarray]:
    """Every member of the archive as an array (never unpickling, never inflating too much).

    The archive is read through :mod:`zipfile`, not ``np.load``: its members' declared
    sizes together are at most :data:`MAX_INFLATED_BYTES`, each member's ``.npy`` header is
    checked (a plain dtype, a shape whose data fits in what the member holds) before its
    data is read, in bounded chunks, into an array of exactly the header's size.
    """
    fd = _open_archive(path)
    members: dict[str, np.ndarray] = {}
    try:
        with os.fdopen(fd, "rb") as f, zipfile.ZipFile(f) as archive:
            infos = archive.infolist()
            declared = sum(info.file_size for info in infos)
            if declared > MAX_INFLATED_BYTES:
                biggest = max(infos, key=lambda info: info.file_size)
                raise GocError(
                    f"{path}: refused: its members inflate to {size_text(declared)} "
                    f"({biggest.filename!r}: {size_text(biggest.file_size)}), more than "
                    f"{size_text(MAX_INFLATED_BYTES)} (MAX_INFLATED_BYTES, the limit of a "
                    "problems file)"
                )
            for info in infos:
                name = info.filename.removesuffix(".npy")
                members[name] = _read_member(path, archive, info, name)
    except _READ_ERRORS as exc:
        raise GocError(f"{path}: not a readable problems file ({exc})") from None
    return members


def _read_member(path: Path, archive: zipfile.ZipFile, info: zipfile.ZipInfo, name: str) -> Any:
    """One member as an array: its ``.npy`` header checked before any data is read."""
    with archive.open(info) as f:
        magic = f.read(8)
        if len(magic) < 8 or not magic.startswith(_NPY_MAGIC):
            raise GocError(f"{path}: member {name!r} is not a plain numeric array")
        version = (magic[6], magic[7])
        if version not in _NPY_HEADERS:
            raise GocError(f"{path}: member {name!r} refused (unsupported .npy version {version})")
        length_format, read_header = _NPY_HEADERS[version]
        length_bytes = f.read(struct.calcsize(length_format))
        (length,) = struct.unpack(length_format, length_bytes)
        if length > _MAX_NPY_HEADER:
            raise GocError(
                f"{path}: member {name!r} refused (a header of {length} bytes, more than "
                f"{_MAX_NPY_HEADER})"
            )
        header = f.read(length)
        try:
            shape, fortran, dtype = read_header(io.BytesIO(length_bytes + header))
        except ValueError as exc:
            raise GocError(f"{path}: member {name!r} refused ({exc})") from None
        if dtype.hasobject:
            raise GocError(
                f"{path}: member {name!r} refused (object arrays are never loaded: loading "
                "one can run code)"
            )
        if any(n < 0 for n in shape):
            raise GocError(f"{path}: member {name!r} refused (negative shape {shape})")
        claimed = math.prod(shape) * dtype.itemsize
        room = info.file_size - len(magic) - len(length_bytes) - length
        if claimed > room:
            raise GocError(
                f"{path}: member {name!r} refused: its header claims {size_text(claimed)} of "
                f"data (shape {shape} of {dtype}) but the member holds {size_text(max(room, 0))}"
            )
        data = _read_exactly(f, claimed)
        while f.read(_CHUNK):  # the rest, so that zipfile checks the member's CRC
            pass
    if len(data) < claimed:
        raise GocError(f"{path}: member {name!r} refused (truncated: data ends early)")
    flat = np.frombuffer(data, dtype=dtype)
    return flat.reshape(shape[::-1]).T if fortran else flat.reshape(shape)


def _read_exactly(f: Any, n: int) -> bytearray:
    """Up to ``n`` bytes of ``f``, in chunks of :data:`_CHUNK` (fewer at its end)."""
    data = bytearray(n)
    view, pos = memoryview(data), 0
    while pos < n:
        chunk = f.read(min(_CHUNK, n - pos))
        if not chunk:
            return data[:pos]
        view[pos : pos + len(chunk)] = chunk
        pos += len(chunk)
    return data


def _open_archive(path: Path) -> int:
    """A descriptor of ``path``: a regular file that starts like a zip archive.

    Raises:
        GocError: Missing, not a regular file (a FIFO is refused without blocking),
            unreadable, empty, an old gzip'd pickle, or not a zip archive.
    """
    try:
        fd = open_regular(path)
    except FileReadError as exc:
        if exc.reason == "no such file":
            raise GocError(f"{path}: no such problems file") from None
        if "regular file" in exc.reason:
            raise GocError(f"{path}: not a problems file ({exc.reason})") from None
        raise GocError(f"{path}: not a readable problems file ({exc.reason})") from None
    try:
        head = os.pread(fd, 4, 0)
        if not head:
            raise GocError(f"{path}: not a readable problems file (the file is empty)")
        if head.startswith(_GZIP_MAGIC):
            raise GocError(
                f"{path}: not a readable problems file: a gzip'd pickle of an older goc "
                f"(problems.pkl.gz), refused because loading a pickle can run code; record "
                f"the run again (goc run record_problems=true writes {FILE_NAME})"
            )
        if head != _ZIP_MAGIC:
            raise GocError(f"{path}: not a readable problems file (not an .npz archive)")
    except OSError as exc:
        os.close(fd)
        raise GocError(f"{path}: not a readable problems file ({exc.strerror})") from None
    except GocError:
        os.close(fd)
        raise
    return fd


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not allowed")


def _finite_float(text: str) -> float:
    value = float(text)
    if not np.isfinite(value):
        raise ValueError(f"number {text} is out of range")
    return value


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out = dict(pairs)
    if len(out) != len(pairs):
        raise ValueError("an object repeats a key")
    return out


def _parse_json(path: Path, raw: np.ndarray) -> Any:
    """The manifest member's JSON (strict: no NaN or infinity, no repeated keys)."""
    try:
        return json.loads(
            raw.tobytes().decode("utf-8"),
            parse_constant=_reject_constant,
            parse_float=_finite_float,
            object_pairs_hook=_unique_keys,
        )
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise GocError(f"{path}: manifest: not valid JSON ({exc})") from None


def _read_manifest(path: Path, raw: np.ndarray | None) -> dict[str, Any]:
    """The checked top level of the manifest."""
    if raw is None:
        raise GocError(f"{path}: not a goc problems file (no {MANIFEST!r} member)")
    if raw.dtype != np.uint8 or raw.ndim != 1:
        raise GocError(f"{path}: manifest: expected a 1-D uint8 array, got {raw.dtype} {raw.shape}")
    data = _parse_json(path, raw)
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise GocError(f"{path}: not a goc problems file (expected format {FORMAT!r})")
    if set(data) != {"format", "version", "meta", "instances"}:
        raise GocError(
            f"{path}: manifest: fields {sorted(data)} (expected format, version, meta, instances)"
        )
    if data["version"] != VERSION or isinstance(data["version"], bool):
        raise GocError(
            f"{path}: manifest: unsupported version {data['version']!r} (this goc reads {VERSION})"
        )
    if not isinstance(data["meta"], dict):
        raise GocError(f"{path}: manifest: meta must be an object")
    _check_slots(path, data["instances"])
    return data


def _check_slots(path: Path, instances: Any) -> None:
    if not isinstance(instances, dict) or set(instances) != set(SLOTS):
        raise GocError(
            f"{path}: manifest: instances must have exactly the slots {', '.join(SLOTS)}"
        )
    for slot in SLOTS:
        if not isinstance(instances[slot], list):
            raise GocError(f"{path}: manifest: instances.{slot} must be a list")


def _check_pools(path: Path, members: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The pool members: exactly :data:`POOLS`, each 1-D of its own dtype."""
    if set(members) != set(POOLS):
        names = ", ".join(sorted(members)) or "none"
        raise GocError(f"{path}: members {names} where {', '.join(POOLS)} belong")
    for name, arr in members.items():
        if arr.dtype != np.dtype(name) or arr.ndim != 1:
            raise GocError(f"{path}: member {name!r}: {arr.dtype.str} {arr.shape} is no 1-D {name}")
    return members


class _SpanCheck:
    """Slices arrays out of the pools by span, checking that spans tile every pool."""

    def __init__(self, path: Path, pools: dict[str, np.ndarray]) -> None:
        self.path, self.pools = path, pools
        self.used: dict[str, list[tuple[int, int, str]]] = {name: [] for name in pools}

    def take(self, span: Any, where: str) -> np.ndarray:
        """The array a span names (a copy); ``where`` names it in errors."""
        if not isinstance(span, dict) or set(span) != {"dtype", "at", "shape"}:
            raise GocError(f"{where}: expected an array span with fields dtype, at, shape")
        name, at, shape = span["dtype"], span["at"], span["shape"]
        if name not in self.pools:
            raise GocError(f"{where}: dtype {name!r} is not one of {', '.join(POOLS)}")
        if not (_is_count(at) and isinstance(shape, list) and all(map(_is_count, shape))):
            raise GocError(f"{where}: at and shape must be integers >= 0")
        size = math.prod(shape)
        pool = self.pools[name]
        if at + size > pool.size:
            raise GocError(f"{where}: the array is missing (span past the end of {name!r})")
        try:
            arr = pool[at : at + size].reshape(shape).copy()
        except (ValueError, OverflowError) as exc:
            raise GocError(f"{where}: shape {shape} is not usable ({exc})") from None
        self.used[name].append((at, at + size, where))
        return arr

    def check_tiled(self) -> None:
        """Raise unless every pool entry belongs to exactly one array."""
        for name, spans in self.used.items():
            end = 0
            for lo, hi, where in sorted(spans):
                if lo != end:
                    what = "overlaps another array" if lo < end else "leaves a gap before it"
                    raise GocError(f"{where}: its span in {name!r} {what}")
                end = hi
            if end != self.pools[name].size:
                raise GocError(f"{self.path}: member {name!r} holds data no array references")


def _is_count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _decode_instance(path: Path, slot: str, i: int, entry: Any, spans: _SpanCheck) -> Instance:
    """One ``(problem, start)``; errors name the file, the instance and the field."""
    where = f"{path}: {slot}[{i}]"
    if not isinstance(entry, dict) or set(entry) != {"problem", "arrays", "start"}:
        raise GocError(f"{where}: expected an object with fields problem, arrays, start")
    if not isinstance(entry["arrays"], dict):
        raise GocError(f"{where}: arrays must be an object")
    arrays = {k: spans.take(v, f"{where}: arrays.{k}") for k, v in entry["arrays"].items()}
    try:
        problem = decode(entry["problem"], arrays, tag=slot)
    except ProblemCodecError as exc:
        raise GocError(f"{where}: {exc}") from None
    return problem, _decode_start(where, slot, problem, entry["start"], spans)


def _decode_start(
    where: str, slot: str, problem: Any, span: Any, spans: _SpanCheck
) -> np.ndarray | None:
    """The waypoint solve's ``w0`` (float64 ``(n,)``, any values); ``None`` elsewhere."""
    if slot != "waypoint":
        if span is not None:
            raise GocError(f"{where}: start: a {slot} instance has no initial point")
        return None
    if span is None:
        raise GocError(f"{where}: start: the initial point is missing")
    start = spans.take(span, f"{where}: start")
    if start.dtype != F8 or start.shape != (problem.n,):
        raise GocError(
            f"{where}: start: {start.dtype.str} {start.shape} where float64 ({problem.n},) belongs"
        )
    return start


class _Waypoint(WaypointSolver):
    def __init__(self, inner: WaypointSolver, sink: list[Instance]) -> None:
        self.inner, self.sink, self.name = inner, sink, inner.name

    def solve(self, problem: Any, w0: np.ndarray) -> WaypointSolution:
        # a copy: the cycle refreshes a waypoint problem in place between events
        self.sink.append((copy.deepcopy(problem), np.array(w0, copy=True)))
        return self.inner.solve(problem, w0)

    def solve_until(self, problem: Any, w0: np.ndarray, deadline: float) -> WaypointSolution:
        self.sink.append((copy.deepcopy(problem), np.array(w0, copy=True)))
        return self.inner.solve_until(problem, w0, deadline)

    def solve_within(self, problem: Any, w0: np.ndarray, limits: SolveLimits) -> WaypointSolution:
        self.sink.append((copy.deepcopy(problem), np.array(w0, copy=True)))
        return self.inner.solve_within(problem, w0, limits)


class _Timing(TimingSolver):
    def __init__(self, inner: TimingSolver, sink: list[Instance]) -> None:
        self.inner, self.sink, self.name = inner, sink, inner.name

    def solve(self, problem: Any) -> TimingSolution:
        self.sink.append((problem, None))
        return self.inner.solve(problem)


class _Horizon(HorizonSolver):
    def __init__(self, inner: HorizonSolver, sink: list[Instance]) -> None:
        self.inner, self.sink, self.name = inner, sink, inner.name

    def solve(self, problem: Any) -> HorizonSolution:
        self.sink.append((problem, None))
        return self.inner.solve(problem)

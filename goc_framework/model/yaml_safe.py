"""Reading task files: a YAML loader that refuses hostile input with a clean error.

Task files come from users, so reading one must end quickly with either the data or a
:class:`~goc_framework.errors.TaskFileError` naming the file and the entry. The loader is
PyYAML's safe loader (no arbitrary objects) with these changes:

- **UTF-8 only**, at most :data:`MAX_FILE_BYTES`; a file that cannot be read (a
  directory, ``/proc/self/mem``, no permission) is a ``TaskFileError``, not an ``OSError``.
- **Duplicate keys** in one mapping are refused (the key, its line and the first one's).
- **Nesting** deeper than :data:`MAX_DEPTH` levels is refused while composing, before any
  recursion gets deep.
- **Aliases**: at most :data:`MAX_ALIASES` alias uses, never an alias inside its own anchor
  (a recursive structure), and at most :data:`MAX_NODES` nodes with every alias expanded,
  counted while composing: a "billion laughs" stops at the count, before anything is built.
- **Scalars** a tag cannot read (``!!int abc``, ``!!bool maybe``, a date ``2001-13-45``)
  and integers of magnitude :data:`MAX_INT` or more (``1000...000`` with 400 digits, a huge
  ``0x...``) are refused with their entry and line, instead of escaping as a ``ValueError``
  or an ``OverflowError`` of a later ``float()``.
- **Floats** follow the YAML 1.2 core schema: ``1e-3``, ``1E5``, ``.5``, ``-2.5e+3`` are
  floats (YAML 1.1, PyYAML's default, reads the first two as strings); ``.inf`` and
  ``.nan`` stay floats, which the task-file checks then refuse where a finite number is
  needed. Everything else (ints, booleans, null) resolves as in PyYAML.

PyYAML's ``CSafeLoader`` composes in C, where no count can be kept, so the loader
(:data:`TaskYamlLoader`) takes libyaml's C *parser* (events) under PyYAML's Python composer
and constructor with these rules: about as fast as ``CSafeLoader``. Without libyaml it is
the pure-Python ``SafeLoader`` with the same rules (:class:`PyTaskLoader`).

:func:`describe` is the bounded description of a value that every task-file message uses
instead of ``repr``: it looks one level deep, so a shared (aliased) structure is never
expanded.
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path
from typing import Any, ClassVar

import yaml
from yaml.composer import Composer
from yaml.constructor import SafeConstructor
from yaml.events import AliasEvent, MappingStartEvent, SequenceStartEvent
from yaml.nodes import MappingNode, Node, ScalarNode
from yaml.resolver import Resolver

from goc_framework.errors import TaskFileError

MAX_FILE_BYTES = 256 * 1024
"""Largest task file read [bytes]: 256 KiB, five times a task of the planner's largest size
(200 nodes: 53 kB; the largest shipped task is 10 kB)."""
MAX_DEPTH = 64
"""Deepest nesting of lists and mappings (a task file needs 6)."""
MAX_ALIASES = 1000
"""Most alias uses (``*name``) in one file: one per node and edge of the largest task the
planner takes, at constant cost each (what they expand to counts against :data:`MAX_NODES`)."""
MAX_NODES = 50_000
"""Most YAML nodes with every alias expanded: seven times a task of the planner's largest
size (200 nodes: 7 100 YAML nodes; the largest shipped task has 1 500)."""

MAX_INT = 2**63
"""Integers of at least this magnitude are refused: no task-file number needs one (every
number is at most 100 in magnitude), and beyond it ``float()`` overflows and ``str()`` hits
Python's digit limit."""

YAML_TAG = "tag:yaml.org,2002:"
FLOAT_TAG = "tag:yaml.org,2002:float"
MERGE_TAG = "tag:yaml.org,2002:merge"
FLOAT_12 = re.compile(
    r"""^(?:[-+]?(?:\.[0-9]+|[0-9]+\.[0-9]*)(?:[eE][-+]?[0-9]+)?
    |[-+]?[0-9]+[eE][-+]?[0-9]+
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.VERBOSE,
)
"""YAML 1.2 core-schema floats, less the plain integers (which stay ints)."""

_SCALARS = (str, int, float, bool, type(None))


class _RefusedError(Exception):
    """A limit or rule broken while composing or constructing; carries the entry path."""

    def __init__(self, entry: str, message: str) -> None:
        super().__init__(message)
        self.entry = entry
        self.message = message


def _resolvers() -> dict[Any, list[tuple[str, re.Pattern[str]]]]:
    """SafeLoader's implicit resolvers with the YAML 1.1 float rule swapped for 1.2's."""
    out = {
        first: [(tag, rx) for tag, rx in resolvers if tag != FLOAT_TAG]
        for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
    }
    for first in "-+0123456789.":
        out.setdefault(first, []).append((FLOAT_TAG, FLOAT_12))
    return out


class _TaskRules:
    """What both loaders add to PyYAML's composer and constructor (mixed in before them).

    Expects the parser's ``check_event``/``peek_event``, the composer's ``anchors`` and
    ``compose_node``, and the constructor's ``construct_object``/``construct_mapping``.
    """

    yaml_implicit_resolvers: ClassVar[dict[Any, list[tuple[str, re.Pattern[str]]]]] = _resolvers()
    anchors: dict[Any, Node]
    check_event: Any
    peek_event: Any

    def _start(self) -> None:
        """Reset the counts (called once the PyYAML parts are initialised)."""
        self._depth = 0
        self._aliases = 0
        self._expanded = 0
        self._sizes: dict[str, int] = {}
        self._path: list[str] = []
        self._paths: dict[int, str] = {}

    def entry(self) -> str:
        """The path of the node being composed, e.g. ``nodes[3].constraints[0]`` (cut if deep)."""
        parts = [p for p in self._path if p]
        if len(parts) > 12:
            parts = [*parts[:8], f"[...{len(parts) - 10} levels...]", *parts[-2:]]
        return "".join(parts).lstrip(".")

    def compose_node(self, parent: Node | None, index: Any) -> Node:
        """Compose one node, counting depth, aliases and expanded size as it goes."""
        self._path.append(_segment(parent, index))
        try:
            if self.check_event(AliasEvent):
                return self._compose_alias(parent, index)
            return self._compose_own(parent, index)
        finally:
            self._path.pop()

    def _compose_alias(self, parent: Node | None, index: Any) -> Node:
        """``*name``: counted, and its anchor's expanded size added to the total."""
        event = self.peek_event()
        line = event.start_mark.line + 1
        self._aliases += 1
        if self._aliases > MAX_ALIASES:
            raise _RefusedError(self.entry(), f"more than {MAX_ALIASES} aliases (line {line})")
        if event.anchor in self.anchors and event.anchor not in self._sizes:
            raise _RefusedError(
                self.entry(), f"alias *{event.anchor} inside its own anchor (line {line})"
            )
        self._count(self._sizes.get(str(event.anchor), 0), line)
        return super().compose_node(parent, index)  # type: ignore[misc]

    def _compose_own(self, parent: Node | None, index: Any) -> Node:
        """A scalar, list or mapping: depth checked, its expanded size kept if anchored."""
        event = self.peek_event()
        line = event.start_mark.line + 1
        start = self._expanded
        self._count(1, line)
        nested = isinstance(event, SequenceStartEvent | MappingStartEvent)
        if nested:
            self._depth += 1
            if self._depth > MAX_DEPTH:
                raise _RefusedError(
                    self.entry(), f"nested deeper than {MAX_DEPTH} levels (line {line})"
                )
        node = super().compose_node(parent, index)  # type: ignore[misc]
        if nested:
            self._depth -= 1
        self._paths[id(node)] = self.entry()
        if event.anchor is not None:
            self._sizes[event.anchor] = self._expanded - start
        return node

    def _count(self, nodes: int, line: int) -> None:
        """Add ``nodes`` to the expanded total, refusing beyond :data:`MAX_NODES`."""
        self._expanded += nodes
        if self._expanded > MAX_NODES:
            raise _RefusedError(
                self.entry(),
                f"more than {MAX_NODES} YAML nodes with aliases expanded (line {line})",
            )

    def construct_object(self, node: Node, deep: bool = False) -> Any:
        """Construct one node, refusing a scalar its tag cannot read and a huge integer.

        PyYAML's constructors raise ``ValueError`` (``!!int abc``, a date ``2001-13-45``, an
        integer of more than 4300 digits), ``KeyError`` (``!!bool maybe``) or
        ``AttributeError`` (``!!timestamp abc``) for such scalars; they become a refusal
        naming the entry and the line.
        """
        line = node.start_mark.line + 1
        try:
            data = super().construct_object(node, deep=deep)  # type: ignore[misc]
        except (ValueError, KeyError, AttributeError, TypeError, OverflowError):
            tag = str(node.tag).replace(YAML_TAG, "!!")
            shown = describe(node.value) if isinstance(node, ScalarNode) else f"a {node.id}"
            raise _RefusedError(
                self._paths.get(id(node), ""), f"cannot read {shown} as {tag} (line {line})"
            ) from None
        if isinstance(data, int) and not isinstance(data, bool) and abs(data) >= MAX_INT:
            raise _RefusedError(
                self._paths.get(id(node), ""),
                f"{describe(data)}: out of range, at most 2**63 in magnitude (line {line})",
            )
        return data

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict[Any, Any]:
        """Construct a mapping, refusing a key given twice (merge keys ``<<`` may override)."""
        if isinstance(node, MappingNode):
            self._check_unique(node)
        return super().construct_mapping(node, deep=deep)  # type: ignore[misc]

    def _check_unique(self, node: MappingNode) -> None:
        """Every key a scalar, none twice (merge keys ``<<`` aside)."""
        seen: dict[Any, int] = {}
        entry = self._paths.get(id(node), "")
        for key_node, _ in node.value:
            line = key_node.start_mark.line + 1
            if not isinstance(key_node, ScalarNode):
                kind = "list" if key_node.id == "sequence" else "mapping"
                raise _RefusedError(entry, f"a key must be a name, not a {kind} (line {line})")
            if key_node.tag == MERGE_TAG:
                continue
            key = self.construct_object(key_node)
            if key in seen:
                raise _RefusedError(
                    entry,
                    f"duplicate key {describe(key)} at line {line} (first at line {seen[key]})",
                )
            seen[key] = line


class PyTaskLoader(_TaskRules, yaml.SafeLoader):
    """The rules on PyYAML's pure-Python ``SafeLoader`` (used where libyaml is missing)."""

    def __init__(self, stream: str) -> None:
        yaml.SafeLoader.__init__(self, stream)
        self._start()

    def fetch_flow_collection_start(self, token_class: type) -> None:
        """Scan ``[`` or ``{``, refusing flow nesting deeper than :data:`MAX_DEPTH`.

        The Python scanner looks up to 1024 characters ahead at a cost that grows with the
        flow level, so deep ``[[[[...`` is cut here, before the composer sees it.
        """
        if self.flow_level >= MAX_DEPTH:
            line = self.get_mark().line + 1
            raise _RefusedError(
                self.entry(), f"nested deeper than {MAX_DEPTH} levels (line {line})"
            )
        super().fetch_flow_collection_start(token_class)


LOADERS: list[type[_TaskRules]] = [PyTaskLoader]
"""Every loader available here: the C-parser one first where libyaml is installed."""

if yaml.__with_libyaml__:
    from yaml._yaml import CParser

    class CTaskLoader(_TaskRules, Composer, CParser, SafeConstructor, Resolver):
        """The rules on libyaml's C parser: events from C, composition and construction in Python.

        ``yaml.CSafeLoader`` composes in C, where no count can be kept; this one keeps C's
        speed (the parser is most of the time) and the Python composer's hooks.
        """

        def __init__(self, stream: str) -> None:
            CParser.__init__(self, stream)
            Composer.__init__(self)
            SafeConstructor.__init__(self)
            Resolver.__init__(self)
            self._start()

    LOADERS.insert(0, CTaskLoader)

TaskYamlLoader = LOADERS[0]
"""The loader :func:`load_yaml` uses."""


def _segment(parent: Node | None, index: Any) -> str:
    """The path segment of a child: ``[i]`` in a list, ``.key`` in a mapping."""
    if parent is None:
        return ""
    if isinstance(index, int):
        return f"[{index}]"
    if isinstance(index, ScalarNode):
        return f".{_clip(str(index.value), 40)}"
    return ".<key>"


def read_text(path: Path) -> str:
    """The file's text, at most :data:`MAX_FILE_BYTES`, decoded as UTF-8.

    Raises:
        TaskFileError: The path is not a regular file, cannot be read, is too large or is
            not UTF-8.
    """
    source = str(path)
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            raise TaskFileError(source, "", "not a regular file")
        with open(path, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise TaskFileError(source, "", f"cannot be read: {exc.strerror or exc}") from None
    if len(data) > MAX_FILE_BYTES:
        raise TaskFileError(
            source,
            "",
            f"larger than {MAX_FILE_BYTES // 1024} KiB, the limit of a task file "
            "(see Limits in docs/task-files.md)",
        )
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise TaskFileError(
            source,
            "",
            f"not UTF-8 text (byte 0x{data[exc.start]:02x} at line {line}, offset {exc.start})",
        ) from None


def load_yaml(path: Path) -> Any:
    """Read and parse one task file with :class:`TaskYamlLoader`.

    Args:
        path: The file.

    Returns:
        The parsed document (``None`` for an empty file).

    Raises:
        TaskFileError: The file cannot be read or decoded, is not valid YAML, or breaks one
            of the limits (duplicate key, depth, aliases, size); the message names the file
            and, where known, the entry and its line.
    """
    return parse_yaml(read_text(path), str(path))


def parse_yaml(text: str, source: str = "<string>", loader_class: type | None = None) -> Any:
    """Parse task-file YAML text (see :func:`load_yaml`).

    Args:
        text: The YAML text.
        source: What errors name as the file.
        loader_class: One of :data:`LOADERS` (default :data:`TaskYamlLoader`).
    """
    loader = (loader_class or TaskYamlLoader)(text)
    try:
        return loader.get_single_data()
    except _RefusedError as exc:
        raise TaskFileError(source, exc.entry, exc.message) from None
    except yaml.YAMLError as exc:
        raise _invalid(source, exc) from None
    except (ValueError, OverflowError) as exc:  # what the rules above leave to PyYAML
        raise TaskFileError(source, "", f"not valid YAML: {_clip(str(exc), 600)}") from None
    finally:
        loader.dispose()


def _invalid(source: str, exc: yaml.YAMLError) -> TaskFileError:
    """The task-file error for a YAML error (libyaml's nesting limit reads as ours)."""
    problem = str(getattr(exc, "problem", "") or "")
    mark = getattr(exc, "problem_mark", None)
    if "maximum nesting depth" in problem and mark is not None:
        return TaskFileError(
            source, "", f"nested deeper than {MAX_DEPTH} levels (line {mark.line + 1})"
        )
    return TaskFileError(source, "", f"not valid YAML: {_clip(str(exc), 600)}")


def _clip(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def describe(value: Any, limit: int = 60) -> str:
    """A short description of a task-file value for an error message; never expands it.

    Scalars are shown by their ``repr`` (cut to ``limit`` characters); a short list of
    scalars as a list; any other list or mapping by its type, length and first keys. Only
    one level is looked at, so a deeply nested or aliased value costs nothing.

    Args:
        value: Any parsed value.
        limit: Longest description of one scalar [characters].

    Returns:
        E.g. ``'1e-3'``, ``[0, 1]``, ``a list of 12 items``, ``a mapping with keys a, b``.
    """
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= MAX_INT:
        digits = int(value.bit_length() * 0.30103) + 1  # repr() of a huge int may raise
        return f"an integer of about {digits} digits"
    if isinstance(value, _SCALARS):
        return _clip(repr(value), limit)
    if isinstance(value, list | tuple):
        if len(value) <= 6 and all(isinstance(v, _SCALARS) for v in value):
            return "[" + ", ".join(describe(v, 20) for v in value) + "]"
        return f"a list of {len(value)} items"
    if isinstance(value, dict):
        first = list(value)[:5]
        keys = [describe(k, 20) if isinstance(k, int) else _clip(str(k), 20) for k in first]
        more = ", ..." if len(value) > 5 else ""
        return f"a mapping with keys {', '.join(keys)}{more}" if keys else "an empty mapping"
    return f"a {type(value).__name__}"

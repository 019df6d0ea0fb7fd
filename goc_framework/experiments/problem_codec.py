"""Recorded subproblems as plain data plus arrays: explicit encoders, strict decoders.

:func:`encode` turns a :class:`~goc_framework.planning.problems.waypoint.WaypointProblem`,
:class:`~goc_framework.planning.problems.timing.TimingProblem` or
:class:`~goc_framework.planning.problems.horizon.HorizonProblem` into a *manifest* (dicts,
lists, strings, finite numbers; JSON-ready) and a dict of numeric arrays that the manifest
references as ``{"array": KEY}``. :func:`decode` rebuilds the problem from both, through
the problem's own constructor, and checks everything on the way: the type tag and its
version, every field name, every array's presence, dtype (``float64``, ``int64`` or
``bool``; never ``object``), shape and finiteness, and every index into the decision
vector. Nothing in a manifest names code: a constraint is its ``type_name`` looked up in
:data:`~goc_framework.model.constraints.registry.CONSTRAINT_TYPES` (plus the implicit
``reach`` the waypoint builder adds) and rebuilt from its dataclass fields.

Manifest of a waypoint problem (``D = 4``, ``n = D * len(index)``)::

    {"type": "waypoint", "version": 1, "assign": [a, ...],
     "paths": {"paths": [[node, ...], ...], "le": [[ja, la, jb, lb], ...], "eq": [...],
               "order": [node, ...]},
     "index": [[agent, node, start], ...],            # W_agent(node) = w[start : start + D]
     "q0": REF (M, D), "lower": REF (n,), "upper": REF (n,), "scale": REF (D,),
     "delta": float [m], "w_guess": REF (n,) or (0,),
     "constraints": [{"type": type_name, "fields": {field: VALUE, ...}}, ...],
     "terms": [{"constraint": i, "label": str, "maps": [{"start": s, "dim": d}, ...]}, ...],
     "map_c": REF,                                     # every map's c, in term order
     "observed": [{"keypoint": k, "term": t, "map": m}    # a constant map of a term
                  | {"keypoint": k, "start": -1, "dim": 3}, ...],  # c from observed_c
     "observed_c": REF}

A constraint ``VALUE`` is ``null``, a bool, an int, a string, a finite float,
``{"tuple": [VALUE, ...]}``, a list of values or an array ``REF``. Timing and horizon
problems list their constructor's fields, arrays as ``REF`` (per-agent tuples as lists of
``REF``, optional ones ``null``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal

import numpy as np

from goc_framework.errors import GocError, choices
from goc_framework.model.constraints import AGENT_DIM, CONSTRAINT_TYPES, POINT_DIM, Constraint
from goc_framework.model.constraints import Reach as _Reach
from goc_framework.model.constraints import ReachHole as _ReachHole
from goc_framework.planning.problems.horizon import POSITION_DIM, HorizonProblem
from goc_framework.planning.problems.nlp import OperandMap, Term
from goc_framework.planning.problems.timing import TimingProblem
from goc_framework.planning.problems.waypoint import WaypointProblem
from goc_framework.planning.traversal import AgentPaths

VERSION = 1
"""Version of every problem type's encoding written here (and the only one read)."""

Manifest = dict[str, Any]
"""Plain data describing one problem (JSON-ready)."""
Arrays = dict[str, np.ndarray]
"""The numeric arrays a manifest references, by key."""
Finite = Literal["finite", "no_nan", "any"]
"""What an array may hold: only finite numbers, also infinities, or anything."""

F8, I8, B1 = np.dtype(np.float64), np.dtype(np.int64), np.dtype(np.bool_)
FIELD_DTYPES = (F8, I8, B1)
"""The dtypes an array-valued constraint field may have."""

IMPLICIT_CONSTRAINTS: dict[str, type[Constraint]] = {c.type_name: c for c in (_Reach, _ReachHole)}
"""Constraint types a builder adds that task files cannot name (not in the registry)."""

_D = AGENT_DIM


class ProblemCodecError(GocError):
    """A problem cannot be encoded, or a manifest and its arrays are not a valid problem.

    Attributes:
        field: Where in the problem, e.g. ``"terms[2].maps[0].start"`` (``""``: the whole).
        reason: What is wrong.
    """

    def __init__(self, field: str, reason: str) -> None:
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}" if field else reason)


def encode(problem: Any) -> tuple[Manifest, Arrays]:
    """Encode one subproblem as plain data plus arrays.

    Args:
        problem: A waypoint, timing or horizon problem.

    Returns:
        ``(manifest, arrays)``; :func:`decode` of both rebuilds an equal problem.

    Raises:
        ProblemCodecError: The problem is of another type, holds a constraint of an
            unregistered class or a non-finite scalar.
    """
    for tag, (cls, encoder, _) in _CODECS.items():
        if type(problem) is cls:
            manifest, arrays = encoder(problem)
            return {"type": tag, "version": VERSION, **manifest}, arrays
    raise ProblemCodecError("", f"cannot encode a {type(problem).__name__}")


def decode(manifest: Any, arrays: Mapping[str, np.ndarray], tag: str | None = None) -> Any:
    """Rebuild a subproblem from :func:`encode`'s output, checking everything.

    Args:
        manifest: The problem's manifest.
        arrays: Its arrays by key; each must be referenced exactly once.
        tag: The type tag the caller expects (``"waypoint"``, ``"timing"``, ``"horizon"``),
            or ``None`` for any.

    Returns:
        The problem.

    Raises:
        ProblemCodecError: Anything unexpected: an unknown type tag or version, unknown or
            missing fields, an unknown constraint type, a missing or unreferenced array, a
            wrong dtype or shape, a non-finite number where none is allowed, an index
            outside the problem.
    """
    data = _fields(manifest, "", {"type", "version"}, extra=True)
    found = data["type"]
    if not isinstance(found, str) or found not in _CODECS:
        raise ProblemCodecError(
            "type", f"unknown problem type {found!r}; known: {choices(_CODECS)}"
        )
    if tag is not None and found != tag:
        raise ProblemCodecError("type", f"a {found} problem where a {tag} problem belongs")
    if _int(data["version"], "version") != VERSION:
        raise ProblemCodecError(
            "version", f"unsupported version {data['version']} (this goc reads {VERSION})"
        )
    reader = ArrayReader(arrays)
    problem = _CODECS[found][2](
        {k: v for k, v in data.items() if k not in ("type", "version")}, reader
    )
    reader.check_all_taken()
    return problem


class ArrayReader:
    """The arrays of one problem: each taken once by reference, with its checks."""

    def __init__(self, arrays: Mapping[str, np.ndarray]) -> None:
        self._arrays = arrays
        self._taken: set[str] = set()

    def take(
        self,
        ref: Any,
        where: str,
        dtypes: Sequence[np.dtype],
        shape: Sequence[int | None] | None = None,
        finite: Finite = "finite",
    ) -> np.ndarray:
        """The array ``ref`` (``{"array": KEY}``) names, checked.

        Args:
            ref: The reference.
            where: The field, for error messages.
            dtypes: The accepted dtypes (exact, native byte order).
            shape: The expected shape, ``None`` entries for any length; ``None``: any.
            finite: What values are allowed.

        Returns:
            The array.

        Raises:
            ProblemCodecError: The reference, the array or its contents are wrong.
        """
        key = _fields(ref, where, {"array"})["array"]
        if not isinstance(key, str):
            raise ProblemCodecError(where, f"an array reference names {key!r}, not a key")
        if key in self._taken:
            raise ProblemCodecError(where, f"array {key!r} is referenced twice")
        if key not in self._arrays:
            raise ProblemCodecError(where, f"array {key!r} is missing")
        arr = self._arrays[key]
        _check_array(arr, where, dtypes, shape, finite)
        self._taken.add(key)
        return arr

    def check_all_taken(self) -> None:
        """Raise unless every array was referenced.

        Raises:
            ProblemCodecError: Some arrays belong to no field.
        """
        extra = sorted(set(self._arrays) - self._taken)
        if extra:
            raise ProblemCodecError("", f"unexpected arrays {', '.join(extra)}")


def _check_array(
    arr: Any,
    where: str,
    dtypes: Sequence[np.dtype],
    shape: Sequence[int | None] | None,
    finite: Finite,
) -> None:
    """Raise unless ``arr`` is an ndarray of one of ``dtypes``, of ``shape``, ``finite``."""
    if not isinstance(arr, np.ndarray):
        raise ProblemCodecError(where, f"expected an array, got {type(arr).__name__}")
    if arr.dtype.hasobject:
        raise ProblemCodecError(where, "object arrays are refused")
    if arr.dtype not in dtypes:
        names = ", ".join(str(d) for d in dtypes)
        raise ProblemCodecError(where, f"dtype {arr.dtype.str} where {names} belongs")
    if shape is not None and not _shape_matches(arr.shape, shape):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ProblemCodecError(where, f"shape {arr.shape} where {want} belongs")
    if arr.dtype == F8 and finite != "any":
        bad = np.isnan(arr) if finite == "no_nan" else ~np.isfinite(arr)
        if bad.any():
            kind = "NaN" if finite == "no_nan" else "non-finite numbers"
            raise ProblemCodecError(where, f"holds {kind}")


def _shape_matches(actual: tuple[int, ...], shape: Sequence[int | None]) -> bool:
    """Whether ``actual`` is ``shape`` (``None`` entries: any length)."""
    if len(actual) != len(shape):
        return False
    return all(s is None or s == a for s, a in zip(shape, actual, strict=True))


# ---------------------------------------------------------------------------- plain data


def _fields(value: Any, where: str, keys: set[str], extra: bool = False) -> dict[str, Any]:
    """``value`` as a dict with exactly ``keys`` (at least them when ``extra``)."""
    if not isinstance(value, dict):
        raise ProblemCodecError(where, f"expected an object, got {type(value).__name__}")
    missing = keys - set(value)
    unknown = set() if extra else set(value) - keys
    if missing or unknown:
        parts = []
        if missing:
            parts.append(f"missing field(s) {', '.join(sorted(missing))}")
        if unknown:
            parts.append(f"unknown field(s) {', '.join(sorted(map(str, unknown)))}")
        raise ProblemCodecError(where, "; ".join(parts))
    return value


def _sub(where: str, name: str | int) -> str:
    """The path of a field (``a.b``) or an item (``a[3]``) below ``where``."""
    if isinstance(name, int):
        return f"{where}[{name}]"
    return f"{where}.{name}" if where else name


def _int(value: Any, where: str, lo: int | None = None, hi: int | None = None) -> int:
    """An int (not a bool) within ``[lo, hi]``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ProblemCodecError(where, f"expected an integer, got {value!r}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ProblemCodecError(where, f"{value} outside [{lo}, {hi}]")
    return value


def _float(value: Any, where: str) -> float:
    """A finite number, as a float."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ProblemCodecError(where, f"expected a number, got {value!r}")
    if not math.isfinite(value):
        raise ProblemCodecError(where, f"{value} is not finite")
    return float(value)


def _str(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise ProblemCodecError(where, f"expected a string, got {value!r}")
    return value


def _list(value: Any, where: str, length: int | None = None) -> list[Any]:
    if not isinstance(value, list):
        raise ProblemCodecError(where, f"expected a list, got {type(value).__name__}")
    if length is not None and len(value) != length:
        raise ProblemCodecError(where, f"{len(value)} entries where {length} belong")
    return value


def _finite_scalar(value: Any, where: str) -> float:
    """Encode a float scalar (finite only: the manifest is strict JSON)."""
    out = float(value)
    if not math.isfinite(out):
        raise ProblemCodecError(where, f"cannot record the non-finite value {out}")
    return out


def _ref(arrays: Arrays, key: str, value: Any, dtype: np.dtype = F8) -> dict[str, str]:
    """Store ``value`` under ``key`` and return its reference."""
    arrays[key] = np.array(value, dtype=dtype)
    return {"array": key}


# ---------------------------------------------------------------------------- constraints


def constraint_class(type_name: str) -> type[Constraint] | None:
    """The class registered (or implicit) under ``type_name``, else ``None``."""
    return CONSTRAINT_TYPES.get(type_name) or IMPLICIT_CONSTRAINTS.get(type_name)


def _init_fields(cls: type[Constraint]) -> list[dataclasses.Field[Any]]:
    return [f for f in dataclasses.fields(cls) if f.init]  # type: ignore[arg-type]


def encode_constraint(c: Constraint, key: str, arrays: Arrays) -> Manifest:
    """``{"type": type_name, "fields": {...}}`` of a registered constraint.

    Args:
        c: The constraint.
        key: Prefix of the keys of its array fields.
        arrays: Where array fields go.

    Returns:
        The constraint's manifest.

    Raises:
        ProblemCodecError: Its class is not the one registered under its ``type_name``.
    """
    cls = type(c)
    if constraint_class(cls.type_name) is not cls:
        raise ProblemCodecError(key, f"{cls.__qualname__} is not a registered constraint class")
    fields = {
        f.name: _encode_value(getattr(c, f.name), f"{key}.{f.name}", arrays)
        for f in _init_fields(cls)
    }
    return {"type": cls.type_name, "fields": fields}


def _encode_value(value: Any, key: str, arrays: Arrays) -> Any:
    """A constraint field's value as plain data (arrays stored under ``key``)."""
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return _finite_scalar(value, key)
    if isinstance(value, np.ndarray) and value.dtype in FIELD_DTYPES:
        return _ref(arrays, key, value, value.dtype)
    if isinstance(value, tuple | list):
        items = [_encode_value(v, f"{key}.{i}", arrays) for i, v in enumerate(value)]
        return {"tuple": items} if isinstance(value, tuple) else items
    raise ProblemCodecError(key, f"cannot record a {type(value).__name__} field")


def decode_constraint(entry: Any, where: str, reader: ArrayReader) -> Constraint:
    """Rebuild a constraint through the registry from its manifest.

    Args:
        entry: ``{"type": type_name, "fields": {...}}``.
        where: The entry's path, for error messages.
        reader: The problem's arrays.

    Returns:
        The constraint.

    Raises:
        ProblemCodecError: Unknown type, wrong field names or values, or a constructor that
            refuses the values.
    """
    data = _fields(entry, where, {"type", "fields"})
    name = _str(data["type"], _sub(where, "type"))
    cls = constraint_class(name)
    if cls is None:
        known = choices([*CONSTRAINT_TYPES, *IMPLICIT_CONSTRAINTS])
        raise ProblemCodecError(
            _sub(where, "type"), f"unknown constraint type {name!r}; known: {known}"
        )
    specs = {f.name: f for f in _init_fields(cls)}
    given = _fields(data["fields"], _sub(where, "fields"), set(specs))
    values = {
        k: _decode_field(v, _annotation(specs[k]), _sub(_sub(where, "fields"), k), reader)
        for k, v in given.items()
    }
    return _build_constraint(cls, values, where)


def _build_constraint(cls: type[Constraint], values: dict[str, Any], where: str) -> Constraint:
    """``cls(**values)``, probed once; any failure of the constructor is bad input."""
    try:
        c = cls(**values)
        c.value(np.zeros(c.size))
    except Exception as exc:  # a registered constructor may raise anything on odd values
        raise ProblemCodecError(where, f"cannot rebuild a {cls.type_name}: {exc}") from None
    return c


def _annotation(spec: dataclasses.Field[Any]) -> str:
    """A field's annotation as written (``"float | None"``), also where it is a type."""
    kind = spec.type
    return kind if isinstance(kind, str) else getattr(kind, "__name__", str(kind))


_SCALAR_CHECKS: dict[str, Callable[[Any, str], Any]] = {
    "str": _str,
    "int": _int,
    "float": _float,
    "float | None": lambda v, w: None if v is None else _float(v, w),
}
"""Checks by a field's annotation, for the simple annotations (others: any plain value)."""


def _decode_field(value: Any, annotation: str, where: str, reader: ArrayReader) -> Any:
    """A constraint field's value, checked against its annotation where that is simple."""
    check = _SCALAR_CHECKS.get(annotation)
    if check is not None:
        return check(value, where)
    if annotation in ("np.ndarray", "ndarray"):
        return reader.take(value, where, FIELD_DTYPES)
    return _decode_value(value, where, reader)


def _decode_value(value: Any, where: str, reader: ArrayReader) -> Any:
    """Any plain constraint value (see the module docstring)."""
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return _float(value, where)
    if isinstance(value, list):
        return [_decode_value(v, _sub(where, i), reader) for i, v in enumerate(value)]
    if isinstance(value, dict) and set(value) == {"array"}:
        return reader.take(value, where, FIELD_DTYPES)
    if isinstance(value, dict) and set(value) == {"tuple"}:
        items = _list(value["tuple"], where)
        return tuple(_decode_value(v, _sub(where, i), reader) for i, v in enumerate(items))
    raise ProblemCodecError(where, f"unexpected value {value!r}")


# ---------------------------------------------------------------------------- waypoint

_WAYPOINT_FIELDS = {
    "assign", "paths", "index", "q0", "lower", "upper", "scale", "delta", "w_guess",
    "constraints", "terms", "map_c", "observed", "observed_c",
}  # fmt: skip


def _concat(parts: Sequence[np.ndarray]) -> np.ndarray:
    return (
        np.concatenate([np.asarray(p, dtype=float).ravel() for p in parts])
        if parts
        else np.zeros(0)
    )


def _encode_waypoint(p: WaypointProblem) -> tuple[Manifest, Arrays]:
    arrays: Arrays = {}
    constraints: list[Manifest] = []
    slot: dict[int, int] = {}  # id(constraint) -> index: shared constraints stay shared
    for t in p.terms:
        if id(t.constraint) not in slot:
            slot[id(t.constraint)] = len(constraints)
            key = f"constraints.{len(constraints)}"
            constraints.append(encode_constraint(t.constraint, key, arrays))
    terms = [
        {
            "constraint": slot[id(t.constraint)],
            "label": t.label,
            "maps": [{"start": int(m.start), "dim": int(m.dim)} for m in t.maps],
        }
        for t in p.terms
    ]
    observed, loose = _encode_observed(p)
    manifest = {
        "assign": [int(a) for a in p.assign],
        "paths": _encode_paths(p.paths),
        "index": [[int(j), v, int(s)] for (j, v), s in p.index.items()],
        "q0": _ref(arrays, "q0", p.q0),
        "lower": _ref(arrays, "lower", p.lower),
        "upper": _ref(arrays, "upper", p.upper),
        "scale": _ref(arrays, "scale", p.scale),
        "delta": _finite_scalar(p.delta, "delta"),
        "w_guess": _ref(arrays, "w_guess", p.w_guess),
        "constraints": constraints,
        "terms": terms,
        "map_c": _ref(arrays, "map_c", _concat([m.c for t in p.terms for m in t.maps])),
        "observed": observed,
        "observed_c": _ref(arrays, "observed_c", _concat(loose)),
    }
    return manifest, arrays


def _encode_paths(paths: AgentPaths) -> Manifest:
    return {
        "paths": [list(path) for path in paths.paths],
        "le": [[int(x) for x in row] for row in paths.le],
        "eq": [[int(x) for x in row] for row in paths.eq],
        "order": list(paths.order),
    }


def _encode_observed(p: WaypointProblem) -> tuple[list[Manifest], list[np.ndarray]]:
    """Observed maps: a reference to the term map it is (same object), else standalone."""
    where = {id(m): (ti, mi) for ti, t in enumerate(p.terms) for mi, m in enumerate(t.maps)}
    out: list[Manifest] = []
    loose: list[np.ndarray] = []
    for m, k in p.observed:
        if id(m) in where:
            ti, mi = where[id(m)]
            out.append({"keypoint": k, "term": ti, "map": mi})
        else:
            out.append({"keypoint": k, "start": int(m.start), "dim": int(m.dim)})
            loose.append(m.c)
    return out, loose


def _decode_waypoint(data: Manifest, reader: ArrayReader) -> WaypointProblem:
    data = _fields(data, "", _WAYPOINT_FIELDS)
    paths = _decode_paths(data["paths"])
    m = len(paths.paths)
    index = _decode_index(data["index"], paths)
    n = _D * len(index)
    lower = reader.take(data["lower"], "lower", (F8,), (n,), "no_nan")
    upper = reader.take(data["upper"], "upper", (F8,), (n,), "no_nan")
    if np.any(lower > upper) or np.any(lower == np.inf) or np.any(upper == -np.inf):
        raise ProblemCodecError("lower", "bounds need lower <= upper, lower < inf, upper > -inf")
    delta = _float(data["delta"], "delta")
    if delta < 0.0:
        raise ProblemCodecError("delta", f"{delta} < 0")
    constraints = [
        decode_constraint(c, _sub("constraints", i), reader)
        for i, c in enumerate(_list(data["constraints"], "constraints"))
    ]
    terms = _decode_terms(data["terms"], data["map_c"], constraints, n, reader)
    guess = reader.take(data["w_guess"], "w_guess", (F8,), (None,))
    if guess.shape[0] not in (0, n):
        raise ProblemCodecError("w_guess", f"shape {guess.shape} where (0,) or ({n},) belongs")
    return WaypointProblem(
        assign=_decode_assign(data["assign"], m),
        paths=paths,
        q0=reader.take(data["q0"], "q0", (F8,), (m, _D)),
        index=index,
        terms=terms,
        lower=lower,
        upper=upper,
        scale=reader.take(data["scale"], "scale", (F8,), (_D,)),
        delta=delta,
        w_guess=guess,
        observed=_decode_observed(data["observed"], data["observed_c"], terms, reader),
    )


def _decode_assign(value: Any, num_agents: int) -> tuple[int, ...]:
    items = _list(value, "assign")
    return tuple(_int(a, _sub("assign", i), 0, num_agents - 1) for i, a in enumerate(items))


def _decode_paths(value: Any) -> AgentPaths:
    data = _fields(value, "paths", {"paths", "le", "eq", "order"})
    paths = tuple(
        tuple(
            _str(v, f"paths.paths[{j}][{i}]") for i, v in enumerate(_list(p, f"paths.paths[{j}]"))
        )
        for j, p in enumerate(_list(data["paths"], "paths.paths"))
    )
    for j, p in enumerate(paths):
        if len(set(p)) != len(p):
            raise ProblemCodecError(f"paths.paths[{j}]", "a node appears twice")
    rows = {name: _decode_rows(data[name], f"paths.{name}", paths) for name in ("le", "eq")}
    order = tuple(
        _str(v, f"paths.order[{i}]") for i, v in enumerate(_list(data["order"], "paths.order"))
    )
    return AgentPaths(paths=paths, le=rows["le"], eq=rows["eq"], order=order)


def _decode_rows(
    value: Any, where: str, paths: tuple[tuple[str, ...], ...]
) -> tuple[tuple[int, int, int, int], ...]:
    """``(j_a, l_a, j_b, l_b)`` rows naming existing waypoints."""
    out = []
    for r, row in enumerate(_list(value, where)):
        at = _sub(where, r)
        ja, la, jb, lb = (_int(x, at) for x in _list(row, at, 4))
        for j, lvl in ((ja, la), (jb, lb)):
            if not (0 <= j < len(paths) and 0 <= lvl < len(paths[j])):
                raise ProblemCodecError(
                    at, f"names waypoint {lvl} of agent {j}, which does not exist"
                )
        out.append((ja, la, jb, lb))
    return tuple(out)


def _decode_index(value: Any, paths: AgentPaths) -> dict[tuple[int, str], int]:
    """``(agent, node) -> start``: one slot of ``D`` per path node, tiling ``w``."""
    index: dict[tuple[int, str], int] = {}
    for i, row in enumerate(_list(value, "index")):
        at = _sub("index", i)
        j_raw, v_raw, s_raw = _list(row, at, 3)
        key = (_int(j_raw, at, 0, len(paths.paths) - 1), _str(v_raw, at))
        if key in index:
            raise ProblemCodecError(at, f"agent {key[0]} at {key[1]!r} appears twice")
        index[key] = _int(s_raw, at, 0)
    expected = {(j, v) for j, path in enumerate(paths.paths) for v in path}
    if set(index) != expected:
        raise ProblemCodecError("index", "its (agent, node) pairs are not those of the paths")
    if sorted(index.values()) != list(range(0, _D * len(index), _D)):
        raise ProblemCodecError("index", f"its starts do not tile w in slots of {_D}")
    return index


def _decode_terms(
    value: Any, map_c: Any, constraints: Sequence[Constraint], n: int, reader: ArrayReader
) -> list[Term]:
    entries = _list(value, "terms")
    specs = [_decode_term_spec(e, _sub("terms", i), constraints, n) for i, e in enumerate(entries)]
    total = sum(d for _, _, maps in specs for _, d in maps)
    c_all = reader.take(map_c, "map_c", (F8,), (total,))
    terms, pos = [], 0
    for ci, label, maps in specs:
        ops = []
        for start, dim in maps:
            ops.append(OperandMap(start, dim, c_all[pos : pos + dim].copy()))
            pos += dim
        terms.append(Term(constraints[ci], tuple(ops), label))
    return terms


def _decode_term_spec(
    entry: Any, where: str, constraints: Sequence[Constraint], n: int
) -> tuple[int, str, list[tuple[int, int]]]:
    """``(constraint index, label, [(start, dim), ...])`` of one term, checked."""
    data = _fields(entry, where, {"constraint", "label", "maps"})
    ci = _int(data["constraint"], _sub(where, "constraint"), 0, len(constraints) - 1)
    operands = constraints[ci].operands
    maps = []
    for k, mp in enumerate(_list(data["maps"], _sub(where, "maps"), len(operands))):
        at = _sub(_sub(where, "maps"), k)
        fields = _fields(mp, at, {"start", "dim"})
        dim = _int(fields["dim"], _sub(at, "dim"), operands[k].dim, operands[k].dim)
        start = _int(fields["start"], _sub(at, "start"), -1, n - dim)
        maps.append((start, dim))
    return ci, _str(data["label"], _sub(where, "label")), maps


def _decode_observed(
    value: Any, observed_c: Any, terms: Sequence[Term], reader: ArrayReader
) -> list[tuple[OperandMap, str]]:
    """Observed keypoint maps: the term maps they are, or standalone constants."""
    entries = _list(value, "observed")
    loose = [e for e in entries if isinstance(e, dict) and "term" not in e]
    c_all = reader.take(observed_c, "observed_c", (F8,), (POINT_DIM * len(loose),))
    out, pos = [], 0
    for i, entry in enumerate(entries):
        at = _sub("observed", i)
        if isinstance(entry, dict) and "term" in entry:
            out.append(_observed_term_map(entry, at, terms))
            continue
        data = _fields(entry, at, {"keypoint", "start", "dim"})
        _int(data["start"], _sub(at, "start"), -1, -1)
        _int(data["dim"], _sub(at, "dim"), POINT_DIM, POINT_DIM)
        mp = OperandMap(-1, POINT_DIM, c_all[pos : pos + POINT_DIM].copy())
        pos += POINT_DIM
        out.append((mp, _str(data["keypoint"], _sub(at, "keypoint"))))
    return out


def _observed_term_map(entry: Any, at: str, terms: Sequence[Term]) -> tuple[OperandMap, str]:
    data = _fields(entry, at, {"keypoint", "term", "map"})
    t = _int(data["term"], _sub(at, "term"), 0, len(terms) - 1)
    k = _int(data["map"], _sub(at, "map"), 0, len(terms[t].maps) - 1)
    mp = terms[t].maps[k]
    if mp.start >= 0 or mp.dim != POINT_DIM:
        raise ProblemCodecError(at, "an observed keypoint must be a constant 3-D operand")
    return mp, _str(data["keypoint"], _sub(at, "keypoint"))


# ---------------------------------------------------------------------------- timing

_TIMING_SCALARS = ("gap", "accel_weight", "tau_min", "tau_max")
_TIMING_FIELDS = {
    "points", "v0", "stops", "le", "eq", "dim_weights", "tau_init", "v_max", "a_max",
    *_TIMING_SCALARS,
}  # fmt: skip


def _refs(
    arrays: Arrays, key: str, values: Sequence[np.ndarray], dtype: np.dtype = F8
) -> list[dict[str, str]]:
    return [_ref(arrays, f"{key}.{j}", v, dtype) for j, v in enumerate(values)]


def _encode_timing(p: TimingProblem) -> tuple[Manifest, Arrays]:
    arrays: Arrays = {}
    manifest: Manifest = {
        "points": _refs(arrays, "points", p.points),
        "v0": _refs(arrays, "v0", p.v0),
        "stops": _refs(arrays, "stops", p.stops, B1),
        "le": _ref(arrays, "le", p.le, I8),
        "eq": _ref(arrays, "eq", p.eq, I8),
        "tau_init": None if p.tau_init is None else _refs(arrays, "tau_init", p.tau_init),
    }
    for name in ("dim_weights", "v_max", "a_max"):
        value = getattr(p, name)
        manifest[name] = None if value is None else _ref(arrays, name, value)
    for name in _TIMING_SCALARS:
        manifest[name] = _finite_scalar(getattr(p, name), name)
    return manifest, arrays


def _decode_timing(data: Manifest, reader: ArrayReader) -> TimingProblem:
    data = _fields(data, "", _TIMING_FIELDS)
    refs = _list(data["points"], "points")
    if not refs:
        raise ProblemCodecError("points", "a timing problem needs at least one agent")
    first = reader.take(refs[0], "points[0]", (F8,), (None, None))
    d = first.shape[1]
    points = [first] + [
        reader.take(r, _sub("points", j), (F8,), (None, d)) for j, r in enumerate(refs[1:], 1)
    ]
    sizes = [pt.shape[0] - 1 for pt in points]
    if min(sizes) < 0:
        raise ProblemCodecError("points", "every agent needs its current configuration (row 0)")

    def per_agent(
        name: str, dtype: np.dtype, shape: Callable[[int], tuple[int, ...]]
    ) -> tuple[np.ndarray, ...]:
        items = _list(data[name], name, len(points))
        return tuple(reader.take(r, _sub(name, j), (dtype,), shape(j)) for j, r in enumerate(items))

    def optional(name: str) -> np.ndarray | None:
        return None if data[name] is None else reader.take(data[name], name, (F8,), (d,))

    tau_init = (
        None if data["tau_init"] is None else per_agent("tau_init", F8, lambda j: (sizes[j],))
    )
    return _construct(
        TimingProblem,
        points=tuple(points),
        v0=per_agent("v0", F8, lambda j: (d,)),
        stops=per_agent("stops", B1, lambda j: (sizes[j],)),
        le=reader.take(data["le"], "le", (I8,), (None, 4)),
        eq=reader.take(data["eq"], "eq", (I8,), (None, 4)),
        dim_weights=optional("dim_weights"),
        tau_init=tau_init,
        v_max=optional("v_max"),
        a_max=optional("a_max"),
        **{name: _float(data[name], name) for name in _TIMING_SCALARS},
    )


def _construct(cls: type, **kwargs: Any) -> Any:
    """``cls(**kwargs)``, its validation errors as codec errors."""
    try:
        return cls(**kwargs)
    except (GocError, ValueError, TypeError) as exc:
        raise ProblemCodecError("", str(exc)) from None


# ---------------------------------------------------------------------------- horizon

_HORIZON_FINITE = ("q0", "qd0", "ref_pos", "ref_vel", "normals")
_HORIZON_LIMITS = ("v_max", "a_max", "lower", "upper")
_HORIZON_SCALARS = ("dt", "min_distance", "w_pos", "w_vel", "w_acc", "w_slack", "w_slack_quad")
_HORIZON_RANGES: dict[str, tuple[float, float]] = {
    "dt": (0.0, 10.0),
    "min_distance": (0.0, 100.0),
    **dict.fromkeys(("w_pos", "w_vel", "w_acc", "w_slack", "w_slack_quad"), (0.0, 1e12)),
}
"""What each recorded horizon scalar may be: ``dt`` [s] in ``(0, 10]``, ``min_distance``
[m] in ``[0, 100]``, the weights in ``[0, 1e12]``."""


def _encode_horizon(p: HorizonProblem) -> tuple[Manifest, Arrays]:
    arrays: Arrays = {}
    manifest: Manifest = {
        name: _ref(arrays, name, getattr(p, name)) for name in (*_HORIZON_FINITE, *_HORIZON_LIMITS)
    }
    for name in _HORIZON_SCALARS:
        manifest[name] = _finite_scalar(getattr(p, name), name)
    return manifest, arrays


def _decode_horizon(data: Manifest, reader: ArrayReader) -> HorizonProblem:
    data = _fields(data, "", {*_HORIZON_FINITE, *_HORIZON_LIMITS, *_HORIZON_SCALARS})
    q0 = reader.take(data["q0"], "q0", (F8,), (None, None))
    m, d = q0.shape
    ref_pos = reader.take(data["ref_pos"], "ref_pos", (F8,), (None, m, d))
    h = ref_pos.shape[0]
    shapes: dict[str, tuple[int, ...]] = {
        "qd0": (m, d),
        "ref_vel": (h, m, d),
        "normals": (h, m * (m - 1) // 2, POSITION_DIM),
    }
    values: dict[str, Any] = {"q0": q0, "ref_pos": ref_pos}
    for name, shape in shapes.items():
        values[name] = reader.take(data[name], name, (F8,), shape)
    for name in _HORIZON_LIMITS:
        values[name] = reader.take(data[name], name, (F8,), (d,), "no_nan")
    for name in _HORIZON_SCALARS:
        values[name] = _in_range(_float(data[name], name), name, *_HORIZON_RANGES[name])
    return _construct(HorizonProblem, **values)


def _in_range(value: float, where: str, low: float, high: float) -> float:
    """``value`` when ``low < value <= high`` (``dt``) or ``low <= value <= high`` (the rest).

    Raises:
        ProblemCodecError: Outside, naming the field and the range (a ``dt`` of 1e308 would
            overflow the problem's ``H dt v_max`` bounds).
    """
    ok = (low < value <= high) if where == "dt" else (low <= value <= high)
    if not ok:
        lo = "(" if where == "dt" else "["
        raise ProblemCodecError(where, f"{value!r} outside {lo}{low:g}, {high:g}]")
    return value


_CODECS: dict[
    str,
    tuple[type, Callable[[Any], tuple[Manifest, Arrays]], Callable[[Manifest, ArrayReader], Any]],
] = {
    "waypoint": (WaypointProblem, _encode_waypoint, _decode_waypoint),
    "timing": (TimingProblem, _encode_timing, _decode_timing),
    "horizon": (HorizonProblem, _encode_horizon, _decode_horizon),
}
"""Type tag -> (problem class, encoder, decoder)."""

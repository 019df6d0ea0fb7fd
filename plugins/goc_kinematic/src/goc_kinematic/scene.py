"""Rigid axis-aligned boxes on a table: parsing ``scene.objects``, placement, support, settling.

Every object (``cube``, ``cup`` or ``box``) is an axis-aligned box given by its centre ``c``
[m] and half extents ``h`` [m]. Its *footprint* is the rectangle ``c_xy +- h_xy``. A free
object rests when its bottom ``c_z - h_z`` lies on its *support*: the table, or the highest
top among the other free objects whose footprint overlaps its own and whose top lies below
its centre (so an object released slightly inside another one snaps onto it rather than
falling through).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from numbers import Real
from typing import Any

import numpy as np

from goc_framework.errors import ConfigError, choices

logger = logging.getLogger(__name__)

OBJECT_KINDS = ("box", "cube", "cup")
"""The object kinds of ``scene.objects`` (all modelled as axis-aligned boxes)."""
DEFAULT_SIZE = 0.05
"""Edge length of an object whose ``size`` is not given [m]."""
JITTER_TRIES = 100
"""How many times a scene's jitter is resampled before falling back to the nominal layout."""
_EPS = 1e-9


@dataclass
class ObjectSpec:
    """One entry of ``scene.objects``.

    Attributes:
        name: Object name.
        kind: ``cube``, ``cup`` or ``box``.
        half: ``(3,)`` half extents [m].
        position: ``(3,)`` nominal centre [m] (its ``z`` only orders stacking).
        jitter: Half-width of the uniform ``x``/``y`` jitter [m].
    """

    name: str
    kind: str
    half: np.ndarray
    position: np.ndarray
    jitter: float = 0.0


@dataclass
class Body:
    """The state of one object.

    Attributes:
        kind: ``cube``, ``cup`` or ``box``.
        half: ``(3,)`` half extents [m].
        centre: ``(3,)`` centre [m].
        tilt: Rotation about the holding gripper's ``x`` axis [rad] (0 when at rest).
    """

    kind: str
    half: np.ndarray
    centre: np.ndarray
    tilt: float = 0.0

    @property
    def bottom(self) -> float:
        """Height of the lowest face [m]."""
        return float(self.centre[2] - self.half[2])

    @property
    def top(self) -> float:
        """Height of the highest face [m]."""
        return float(self.centre[2] + self.half[2])


def vector(value: Any, length: int, what: str) -> np.ndarray:
    """``value`` as ``length`` finite floats; a ConfigError names ``what``."""
    try:
        vec = np.array([float(v) for v in value], dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{what} must be a list of {length} numbers, got {value!r}") from exc
    if vec.shape != (length,) or not np.all(np.isfinite(vec)):
        raise ConfigError(f"{what} must be a list of {length} finite numbers, got {value!r}")
    return vec


def parse_object(name: str, entry: Any) -> ObjectSpec:
    """Validate one ``scene.objects`` entry.

    Args:
        name: Object name.
        entry: Mapping with ``kind``, ``size`` (scalar or ``[sx, sy, sz]`` [m]),
            ``position`` (``[x, y]`` or ``[x, y, z]`` [m]) and optional ``jitter`` [m]
            (``yaw`` is accepted and ignored).

    Returns:
        The parsed object.

    Raises:
        ConfigError: A field is missing or has a bad value.
    """
    where = f"scene.objects.{name}"
    if not isinstance(entry, Mapping):
        raise ConfigError(f"{where} must be a mapping, got {entry!r}")
    kind = str(entry.get("kind", "cube"))
    if kind not in OBJECT_KINDS:
        raise ConfigError(f"{where}.kind: unknown kind {kind!r}; valid: {choices(OBJECT_KINDS)}")
    size = entry.get("size", DEFAULT_SIZE)
    if isinstance(size, Real):
        size = [size] * 3
    dims = vector(size, 3, f"{where}.size")
    if np.any(dims <= 0):
        raise ConfigError(f"{where}.size must be positive, got {size!r}")
    if "position" not in entry:
        raise ConfigError(f"{where}: missing 'position' ([x, y, z] [m])")
    raw = entry["position"]
    if isinstance(raw, Sequence) and not isinstance(raw, str) and len(raw) == 2:
        raw = [*raw, 0.0]  # [x, y]: z only orders stacking
    position = vector(raw, 3, f"{where}.position")
    jitter = entry.get("jitter", 0.0)
    if not isinstance(jitter, Real) or not np.isfinite(jitter) or jitter < 0:
        raise ConfigError(f"{where}.jitter must be a non-negative number [m], got {jitter!r}")
    return ObjectSpec(name, kind, dims / 2.0, position, float(jitter))


def parse_objects(objects: Any) -> list[ObjectSpec]:
    """Validate ``scene.objects`` (name -> entry) into object specs, in file order."""
    if not isinstance(objects, Mapping):
        raise ConfigError(f"scene.objects must map object names to entries, got {objects!r}")
    return [parse_object(str(name), entry) for name, entry in objects.items()]


def footprints_overlap(
    a_xy: np.ndarray, a_half: np.ndarray, b_xy: np.ndarray, b_half: np.ndarray
) -> bool:
    """Whether two footprints share an area (touching edges do not count)."""
    gap = np.abs(np.asarray(a_xy)[:2] - np.asarray(b_xy)[:2]) - (a_half[:2] + b_half[:2])
    return bool(np.all(gap < -_EPS))


def _overlap(specs: list[ObjectSpec], xy: list[np.ndarray], i: int, k: int) -> bool:
    """Whether objects ``i`` and ``k`` overlap when centred at ``xy[i]`` and ``xy[k]``."""
    return footprints_overlap(xy[i], specs[i].half, xy[k], specs[k].half)


def _jittered_xy(specs: list[ObjectSpec], rng: np.random.Generator) -> list[np.ndarray]:
    """Jittered ``x, y`` of every object, resampled while new footprint overlaps appear.

    Pairs whose nominal footprints overlap (an intended stack) are exempt. After
    :data:`JITTER_TRIES` failed samples the nominal layout is used.
    """
    nominal = [s.position[:2].copy() for s in specs]
    count = len(specs)
    pairs = [(i, k) for i in range(count) for k in range(i + 1, count)]
    pairs = [(i, k) for i, k in pairs if not _overlap(specs, nominal, i, k)]
    if not any(s.jitter > 0 for s in specs):
        return nominal
    for _ in range(JITTER_TRIES):
        xy = [c + rng.uniform(-s.jitter, s.jitter, 2) for c, s in zip(nominal, specs, strict=True)]
        if not any(_overlap(specs, xy, i, k) for i, k in pairs):
            return xy
    logger.warning("no overlap-free jitter in %d tries; using the nominal layout", JITTER_TRIES)
    return nominal


def place_objects(
    specs: list[ObjectSpec], rng: np.random.Generator, table_height: float
) -> dict[str, Body]:
    """Jitter the objects and stack them at rest, lowest nominal ``z`` first (ties: file order).

    Args:
        specs: The parsed objects.
        rng: Seeded generator for the jitter.
        table_height: Height of the table surface [m].

    Returns:
        Object name -> body, in file order.
    """
    xy = _jittered_xy(specs, rng)
    order = sorted(range(len(specs)), key=lambda i: (specs[i].position[2], i))
    placed: dict[str, Body] = {}
    for i in order:
        s = specs[i]
        below = [
            b.top for b in placed.values() if footprints_overlap(b.centre, b.half, xy[i], s.half)
        ]
        z = max([table_height, *below]) + s.half[2]
        placed[s.name] = Body(s.kind, s.half.copy(), np.array([xy[i][0], xy[i][1], z]))
    return {s.name: placed[s.name] for s in specs}


def support_height(body: Body, others: Iterable[Body], table_height: float) -> float:
    """Height [m] ``body`` comes to rest at when dropped straight down among ``others``."""
    tops = [
        o.top
        for o in others
        if o.top <= body.centre[2] + _EPS
        and footprints_overlap(o.centre, o.half, body.centre, body.half)
    ]
    return max([table_height, *tops])


def settle(bodies: Mapping[str, Body], free: Iterable[str], table_height: float) -> list[str]:
    """Drop every free object onto its support, lowest first; held objects neither move nor support.

    Args:
        bodies: Object name -> body (changed in place).
        free: Names of the objects no gripper holds.
        table_height: Height of the table surface [m].

    Returns:
        Names of the objects that moved.
    """
    order = sorted(free, key=lambda n: (bodies[n].bottom, n))
    done: list[Body] = []
    moved: list[str] = []
    for name in order:
        body = bodies[name]
        z = support_height(body, done, table_height) + body.half[2]
        if abs(z - body.centre[2]) > _EPS:
            moved.append(name)
        body.centre[2] = z
        body.tilt = 0.0
        done.append(body)
    return moved

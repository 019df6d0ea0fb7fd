"""Scene descriptions shared by the worlds: parsing ``scene.objects`` and jittered layouts.

A task file's ``scene.objects`` maps object names to ``{kind, size, position, jitter}``; every
world builds its objects from these specs (the kinematic world as boxes, ManiSkill as rigid
bodies). ``jittered_xy`` draws the randomised horizontal layout from a seeded generator, so the
same seed gives the same layout in every world. ``check_values`` checks the scene's names and
numbers (strings, finite and bounded) when the task file is read, before any world sees it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from numbers import Real
from typing import Any

import numpy as np

from goc_framework.errors import ConfigError, choices
from goc_framework.model.colors import default_color, parse_color
from goc_framework.model.constraints.base import (
    MAX_MAGNITUDE,
    ArgValueError,
    read_name,
    read_number,
)
from goc_framework.model.yaml_safe import describe

logger = logging.getLogger(__name__)

OBJECT_KINDS = ("box", "cube", "cup")
"""The object kinds of ``scene.objects`` (all modelled as axis-aligned boxes)."""
HANDLE_SIDES = {"+x": (0, 1.0), "-x": (0, -1.0), "+y": (1, 1.0), "-y": (1, -1.0)}
"""``handle.side`` -> (object-frame axis index, sign)."""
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
        handle: A cup's handle, or ``None``: a box of size ``(length, width, height)`` [m]
            sticking out of the middle of the wall on :attr:`handle_side`, flush with its
            rim (a grasp point off the opening; bind it with a keypoint ``offset``).
        handle_side: The object-frame axis the handle points along: ``+x``, ``-x``, ``+y``
            or ``-y``.
        color: ``(r, g, b)`` in ``[0, 1]`` (``scene.objects.NAME.color``; by
            :func:`parse_objects`, the palette's default for its place when not given), or
            ``None`` from :func:`parse_object` without one.
    """

    name: str
    kind: str
    half: np.ndarray
    position: np.ndarray
    jitter: float = 0.0
    handle: np.ndarray | None = None
    handle_side: str = "+y"
    color: tuple[float, float, float] | None = None

    def handle_box(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Centre and half extents [m] of the handle in the object's frame, or ``None``."""
        if self.handle is None:
            return None
        length, width, height = (float(v) for v in self.handle)
        axis = HANDLE_SIDES[self.handle_side]
        centre = np.zeros(3)
        centre[axis[0]] = axis[1] * (self.half[axis[0]] + length / 2)
        centre[2] = self.half[2] - height / 2
        half = np.full(3, width / 2)
        half[axis[0]], half[2] = length / 2, height / 2
        return centre, half


def vector(value: Any, length: int, what: str) -> np.ndarray:
    """``value`` as ``length`` finite floats; a ConfigError names ``what``."""
    if isinstance(value, str | bytes | Mapping):
        raise ConfigError(f"{what} must be a list of {length} numbers, got {describe(value)}")
    try:
        vec = np.array([float(v) for v in value], dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(
            f"{what} must be a list of {length} numbers, got {describe(value)}"
        ) from exc
    if vec.shape != (length,) or not np.all(np.isfinite(vec)):
        raise ConfigError(
            f"{what} must be a list of {length} finite numbers, got {describe(value)}"
        )
    return vec


def _bounded(vec: np.ndarray, what: str, raw: Any) -> np.ndarray:
    """``vec`` when every entry is at most :data:`MAX_MAGNITUDE` [m] in magnitude."""
    if np.any(np.abs(vec) > MAX_MAGNITUDE):
        raise ConfigError(
            f"{what} must be at most {MAX_MAGNITUDE:g} m in magnitude, got {describe(raw)}"
        )
    return vec


def parse_object(name: str, entry: Any) -> ObjectSpec:
    """Validate one ``scene.objects`` entry.

    Args:
        name: Object name.
        entry: Mapping with ``kind``, ``size`` (scalar or ``[sx, sy, sz]`` [m]),
            ``position`` (``[x, y]`` or ``[x, y, z]`` [m]), optional ``jitter`` [m],
            ``color`` (a palette name or ``[r, g, b]`` in ``[0, 1]``, see
            :mod:`goc_framework.model.colors`) and, for a cup, an optional
            ``handle: {size: [length, width, height], side}`` (``yaw`` is accepted and
            ignored).

    Returns:
        The parsed object.

    Raises:
        ConfigError: A field is missing or has a bad value.
    """
    where = f"scene.objects.{name}"
    if not isinstance(entry, Mapping):
        raise ConfigError(f"{where} must be a mapping, got {describe(entry)}")
    kind = entry.get("kind", "cube")
    if not isinstance(kind, str) or kind not in OBJECT_KINDS:
        raise ConfigError(
            f"{where}.kind: unknown kind {describe(kind)}; valid: {choices(OBJECT_KINDS)}"
        )
    size = entry.get("size", DEFAULT_SIZE)
    if isinstance(size, Real):
        size = [size] * 3
    dims = _bounded(vector(size, 3, f"{where}.size"), f"{where}.size", size)
    if np.any(dims <= 0):
        raise ConfigError(f"{where}.size must be positive, got {describe(size)}")
    if "position" not in entry:
        raise ConfigError(f"{where}: missing 'position' ([x, y, z] [m])")
    raw = entry["position"]
    if isinstance(raw, Sequence) and not isinstance(raw, str) and len(raw) == 2:
        raw = [*raw, 0.0]  # [x, y]: z only orders stacking
    position = _bounded(vector(raw, 3, f"{where}.position"), f"{where}.position", raw)
    jitter = entry.get("jitter", 0.0)
    if (
        not isinstance(jitter, Real)
        or not np.isfinite(float(jitter))
        or not 0 <= float(jitter) <= MAX_MAGNITUDE
    ):
        raise ConfigError(
            f"{where}.jitter must be a non-negative number [m] of at most {MAX_MAGNITUDE:g}, "
            f"got {describe(jitter)}"
        )
    handle, side = _handle(where, kind, entry.get("handle"))
    raw_color = entry.get("color")
    color = None if raw_color is None else parse_color(raw_color, f"{where}.color")
    return ObjectSpec(name, kind, dims / 2.0, position, float(jitter), handle, side, color)


def _handle(where: str, kind: str, raw: Any) -> tuple[np.ndarray | None, str]:
    """Validate ``handle: {size: [length, width, height], [side: +y]}`` of a cup."""
    if raw is None:
        return None, "+y"
    if kind != "cup":
        raise ConfigError(f"{where}.handle: only a cup has a handle, not a {kind!r}")
    if not isinstance(raw, Mapping) or "size" not in raw:
        raise ConfigError(f"{where}.handle must be {{size: [length, width, height], side}}")
    unknown = sorted(str(k)[:40] for k in set(raw) - {"size", "side"})
    if unknown:
        raise ConfigError(f"{where}.handle: unknown key(s) {unknown}; valid: size, side")
    size = _bounded(
        vector(raw["size"], 3, f"{where}.handle.size"), f"{where}.handle.size", raw["size"]
    )
    if np.any(size <= 0):
        raise ConfigError(f"{where}.handle.size must be positive, got {describe(raw['size'])}")
    side = raw.get("side", "+y")
    if not isinstance(side, str) or side not in HANDLE_SIDES:
        raise ConfigError(f"{where}.handle.side={describe(side)}; valid: {choices(HANDLE_SIDES)}")
    return size, side


def parse_objects(objects: Any) -> list[ObjectSpec]:
    """Validate ``scene.objects`` (name -> entry) into object specs, in file order."""
    if not isinstance(objects, Mapping):
        raise ConfigError(
            f"scene.objects must map object names to entries, got {describe(objects)}"
        )
    for name in objects:
        if not isinstance(name, str):
            raise ConfigError(
                f"scene.objects: an object name must be a string, got {describe(name)}"
            )
    specs = [parse_object(name, entry) for name, entry in objects.items()]
    for i, spec in enumerate(specs):
        if spec.color is None:
            spec.color = default_color(i)
    return specs


class SceneValueError(ConfigError):
    """A name or number of a task's ``scene`` is wrong (the task file names the file).

    Attributes:
        entry: Where, e.g. ``"scene.objects.red.size"``.
        message: What is wrong.
    """

    def __init__(self, entry: str, message: str) -> None:
        super().__init__(f"{entry}: {message}")
        self.entry = entry
        self.message = message


def check_values(scene: Mapping[str, Any]) -> None:
    """The names and numbers of a task's ``scene``, checked when the task file is read.

    Object names and ``kind`` are strings; ``size``, ``position``, ``jitter`` and
    ``handle.size`` are finite numbers of magnitude at most :data:`MAX_MAGNITUDE` [m]
    (``size`` positive, ``jitter`` non-negative); no number anywhere in the scene (a cloth's
    ``damping``, ``liquid.radius``) is NaN or infinite. The rest of each object's shape is
    its world's to check (:func:`parse_object`, the world plugins).

    Raises:
        SceneValueError: The first wrong name or number.
    """
    objects = scene.get("objects")
    if objects is not None:
        if not isinstance(objects, Mapping):
            raise SceneValueError(
                "scene.objects", f"must map object names to entries, got {describe(objects)}"
            )
        for name, obj in objects.items():
            _check_object(name, obj)
    _check_finite("scene", scene)


def _checked(entry: str, read: Callable[..., Any], value: Any, *args: Any) -> Any:
    """``read(value, *args)`` with its :class:`ArgValueError` as a :class:`SceneValueError`."""
    try:
        return read(value, *args)
    except ArgValueError as exc:
        raise SceneValueError(entry, str(exc)) from None


def _check_object(name: Any, obj: Any) -> None:
    """One ``scene.objects`` entry: its name, ``kind`` and geometry numbers."""
    _checked("scene.objects", read_name, name, "object name")
    entry = f"scene.objects.{name}"
    if not isinstance(obj, Mapping):
        raise SceneValueError(
            entry, f"must be a mapping {{kind, size, position}}, got {describe(obj)}"
        )
    if "kind" in obj:
        _checked(f"{entry}.kind", read_name, obj["kind"], "object kind")
    if "size" in obj:
        _check_numbers(f"{entry}.size", obj["size"], (2, 3), positive=True, scalar=True)
    if "position" in obj:
        _check_numbers(f"{entry}.position", obj["position"], (2, 3))
    if "jitter" in obj and _checked(f"{entry}.jitter", read_number, obj["jitter"]) < 0:
        raise SceneValueError(
            f"{entry}.jitter", f"must not be negative, got {describe(obj['jitter'])}"
        )
    if obj.get("color") is not None:
        try:
            parse_color(obj["color"], f"{entry}.color")
        except ConfigError as exc:
            raise SceneValueError(f"{entry}.color", str(exc).split(": ", 1)[-1]) from None
    handle = obj.get("handle")
    if isinstance(handle, Mapping) and "size" in handle:
        _check_numbers(f"{entry}.handle.size", handle["size"], (3,), positive=True)


def _check_numbers(
    entry: str, value: Any, lengths: tuple[int, ...], positive: bool = False, scalar: bool = False
) -> None:
    """A list of ``lengths`` finite numbers [m] (or one number, where ``scalar``)."""
    if scalar and not isinstance(value, list | tuple | np.ndarray):
        _checked(entry, read_number, value, positive)
        return
    if not isinstance(value, list | tuple | np.ndarray) or len(value) not in lengths:
        counts = " or ".join(map(str, lengths))
        what = "a number or a list of" if scalar else "a list of"
        raise SceneValueError(entry, f"must be {what} {counts} numbers [m], got {describe(value)}")
    for i, v in enumerate(value):
        _checked(
            f"{entry}[{i}]", read_number, v.item() if isinstance(v, np.generic) else v, positive
        )


def _check_finite(entry: str, value: Any) -> None:
    """No NaN or infinity anywhere in ``value`` (in file order, no recursion, shared parts once)."""
    todo: list[tuple[str, Any]] = [(entry, value)]
    seen: set[int] = set()
    while todo:
        where, v = todo.pop()
        if isinstance(v, float) and not np.isfinite(v):
            raise SceneValueError(where, f"must be a finite number, got {describe(v)}")
        if not isinstance(v, Mapping | list | tuple) or id(v) in seen:
            continue
        seen.add(id(v))
        items = list(v.items() if isinstance(v, Mapping) else enumerate(v))
        todo.extend(
            (f"{where}[{k}]" if isinstance(k, int) else f"{where}.{str(k)[:40]}", x)
            for k, x in reversed(items)
        )


def footprints_overlap(
    a_xy: np.ndarray, a_half: np.ndarray, b_xy: np.ndarray, b_half: np.ndarray
) -> bool:
    """Whether two footprints share an area (touching edges do not count)."""
    gap = np.abs(np.asarray(a_xy)[:2] - np.asarray(b_xy)[:2]) - (a_half[:2] + b_half[:2])
    return bool(np.all(gap < -_EPS))


def _overlap(specs: list[ObjectSpec], xy: list[np.ndarray], i: int, k: int) -> bool:
    """Whether objects ``i`` and ``k`` overlap when centred at ``xy[i]`` and ``xy[k]``."""
    return footprints_overlap(xy[i], specs[i].half, xy[k], specs[k].half)


def jittered_xy(specs: list[ObjectSpec], rng: np.random.Generator) -> list[np.ndarray]:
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


def stacked_centres(
    specs: list[ObjectSpec], xy: list[np.ndarray], table_height: float
) -> list[np.ndarray]:
    """Centres [m] of the objects at rest at ``xy``, in file order.

    Lowest nominal ``z`` first (ties: file order), each object rests on the table or on the
    highest top among the already placed objects whose footprint overlaps its own.
    """
    order = sorted(range(len(specs)), key=lambda i: (specs[i].position[2], i))
    centres: dict[int, np.ndarray] = {}
    for i in order:
        s = specs[i]
        tops = [
            centres[k][2] + specs[k].half[2]
            for k in centres
            if footprints_overlap(centres[k], specs[k].half, xy[i], s.half)
        ]
        centres[i] = np.array([xy[i][0], xy[i][1], max([table_height, *tops]) + s.half[2]])
    return [centres[i] for i in range(len(specs))]

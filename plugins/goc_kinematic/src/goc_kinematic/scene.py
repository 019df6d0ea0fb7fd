"""Rigid axis-aligned boxes on a table: placement, support, settling.

Every object (``cube``, ``cup`` or ``box``) is an axis-aligned box given by its centre ``c``
[m] and half extents ``h`` [m]. Its *footprint* is the rectangle ``c_xy +- h_xy``. A free
object rests when its bottom ``c_z - h_z`` lies on its *support*: the table, or the highest
top among the other free objects whose footprint overlaps its own and whose top lies below
its centre (so an object released slightly inside another one snaps onto it rather than
falling through).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from goc_framework.model.scene import (
    OBJECT_KINDS,
    ObjectSpec,
    footprints_overlap,
    jittered_xy,
    parse_object,
    parse_objects,
    stacked_centres,
    vector,
)

__all__ = [
    "OBJECT_KINDS",
    "Body",
    "ObjectSpec",
    "footprints_overlap",
    "parse_object",
    "parse_objects",
    "place_objects",
    "settle",
    "support_height",
    "vector",
]

_EPS = 1e-9


@dataclass
class Body:
    """The state of one object.

    Attributes:
        kind: ``cube``, ``cup`` or ``box``.
        half: ``(3,)`` half extents [m].
        centre: ``(3,)`` centre [m].
        tilt: Rotation about the holding gripper's ``x`` axis [rad] (0 when at rest).
        color: ``(r, g, b)`` in ``[0, 1]`` the cameras render it in (``None``: grey).
    """

    kind: str
    half: np.ndarray
    centre: np.ndarray
    tilt: float = 0.0
    color: tuple[float, float, float] | None = None

    @property
    def bottom(self) -> float:
        """Height of the lowest face [m]."""
        return float(self.centre[2] - self.half[2])

    @property
    def top(self) -> float:
        """Height of the highest face [m]."""
        return float(self.centre[2] + self.half[2])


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
    centres = stacked_centres(specs, jittered_xy(specs, rng), table_height)
    return {
        s.name: Body(s.kind, s.half.copy(), c, color=s.color)
        for s, c in zip(specs, centres, strict=True)
    }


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

"""Drawing a random relocation of an object ("object locations altered", paper Sec. IV-B).

A ``relocate`` disturbance moves one body that nobody has touched yet to a random spot
on the table. Both worlds share this pure drawing step (:func:`choose`); each world only
says where the bodies are and which it holds, and then puts the body there.

A spot ``p = (x, y)`` is drawn uniformly from the rectangle ``region`` and kept when

- some agent reaches it: ``|(x, y, z) - base_j| <= reach_j`` for at least one agent ``j``
  with a base and a reach (``z`` is the body's current height);
- it lies at least ``min_shift`` [m] from where the body is, so the move is real;
- it lies at least ``clearance`` [m] (horizontally) from every other body and from every
  point in ``keep_clear`` (fixed keypoints such as goals), so the body lands on the table.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from goc_framework.errors import ConfigError, GocError, choices

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from goc_framework.model.graph import Agent

TRIES = 500
"""Rejection-sampling draws before a relocation is declared impossible."""
MIN_SHIFT = 0.2
"""Default least distance a relocated body moves [m]."""
CLEARANCE = 0.1
"""Default least horizontal distance from other bodies and fixed keypoints [m]."""
STREAM = 0xD157
"""Mixed into the episode seed for the relocation generators, so that drawing a relocation
never shifts the scene's own random draws."""
UNTOUCHED = 0.01
"""A free body within this distance of where the episode put it counts as untouched [m]."""
PARAMETERS: tuple[str, ...] = ("object", "region", "min_shift", "clearance")
"""The ``relocate`` disturbance's parameters (both worlds)."""


@dataclass(frozen=True)
class Relocation:
    """Where a relocation may put a body.

    Attributes:
        region: ``(2, 2)`` rectangle ``[[x_min, y_min], [x_max, y_max]]`` [m].
        min_shift: Least horizontal move [m].
        clearance: Least horizontal distance to other bodies and ``keep_clear`` points [m].
    """

    region: np.ndarray
    min_shift: float = MIN_SHIFT
    clearance: float = CLEARANCE

    @classmethod
    def from_params(
        cls, region: object, min_shift: object = None, clearance: object = None
    ) -> Relocation:
        """Validate a disturbance's parameters.

        Raises:
            ConfigError: ``region`` is missing or not ``[[x_min, y_min], [x_max, y_max]]``
                with ``min < max``, or a distance is negative.
        """
        if region is None:
            raise ConfigError(
                "relocate needs `region`: [[x_min, y_min], [x_max, y_max]] [m], the table "
                "area the body may land in"
            )
        try:
            box = np.asarray(region, dtype=float)
        except (TypeError, ValueError):
            box = np.zeros(0)
        if box.shape != (2, 2) or not np.all(np.isfinite(box)) or np.any(box[0] >= box[1]):
            raise ConfigError(
                f"relocate region {region!r} must be [[x_min, y_min], [x_max, y_max]] [m] "
                "with x_min < x_max and y_min < y_max"
            )
        shift = MIN_SHIFT if min_shift is None else float(min_shift)  # type: ignore[arg-type]
        clear = CLEARANCE if clearance is None else float(clearance)  # type: ignore[arg-type]
        if shift < 0 or clear < 0:
            raise ConfigError(
                f"relocate min_shift ({shift}) and clearance ({clear}) must be >= 0 [m]"
            )
        return cls(box, shift, clear)


@dataclass
class Draws:
    """The random generators of an episode's relocations, one per decision.

    The body and the spot come from separate streams, so that a seed puts a relocated body
    at the same spot whatever the number of untouched bodies at that moment (which depends
    on the planner): two planners run on one seed meet the same disturbance.

    Attributes:
        pick: Chooses the body.
        spot: Draws the spot.
    """

    pick: np.random.Generator
    spot: np.random.Generator

    @classmethod
    def from_seed(cls, seed: int) -> Draws:
        """The generators of episode ``seed``."""
        return cls(
            np.random.default_rng([int(seed), STREAM, 0]),
            np.random.default_rng([int(seed), STREAM, 1]),
        )


def untouched(
    centres: Mapping[str, np.ndarray], start: Mapping[str, np.ndarray], held: set[str]
) -> list[str]:
    """The bodies no gripper holds that lie within :data:`UNTOUCHED` of their start [m]."""
    return [
        n
        for n, c in centres.items()
        if n not in held
        and n in start
        and np.linalg.norm(np.asarray(c, float) - np.asarray(start[n], float)) <= UNTOUCHED
    ]


def pick_body(
    rng: np.random.Generator, movable: Sequence[str], name: str | None, known: Sequence[str]
) -> str | None:
    """The body to relocate: ``name`` if given, else one of ``movable`` drawn at random.

    Returns:
        The body, or ``None`` when ``name`` is not given and nothing may move.

    Raises:
        ConfigError: ``name`` is not one of ``known``.
    """
    if name is not None:
        if name not in known:
            raise ConfigError(f"relocate: unknown object {name!r}; valid: {choices(known)}")
        return name
    if not movable:
        return None
    return str(movable[int(rng.integers(len(movable)))])


def draw_spot(
    rng: np.random.Generator,
    name: str,
    centres: Mapping[str, np.ndarray],
    agents: Sequence[Agent],
    spec: Relocation,
    keep_clear: Sequence[np.ndarray] = (),
) -> np.ndarray:
    """Draw a new ``(x, y)`` [m] for body ``name`` (see the module docstring).

    Args:
        rng: The world's disturbance generator (seeded from the episode seed).
        name: The body to move.
        centres: Body name -> ``(3,)`` centre now [m].
        agents: The task's agents (their bases and reaches).
        spec: The region and distances.
        keep_clear: Further points to stay ``spec.clearance`` away from [m].

    Returns:
        ``(2,)`` the new horizontal position [m].

    Raises:
        GocError: No spot met the conditions in :data:`TRIES` draws.
    """
    here = np.asarray(centres[name], float)
    others = [np.asarray(c, float)[:2] for n, c in centres.items() if n != name]
    others += [np.asarray(p, float)[:2] for p in keep_clear]
    reachers = [
        (np.asarray(a.base, float), float(a.reach))
        for a in agents
        if a.base is not None and a.reach is not None
    ]
    lo, hi = spec.region
    for _ in range(TRIES):
        xy = np.asarray(rng.uniform(lo, hi))  # (2,) bounds: a (2,) array (the stub says float)
        point = np.array([*xy, here[2]])
        if reachers and not any(np.linalg.norm(point - b) <= r for b, r in reachers):
            continue
        if np.linalg.norm(xy - here[:2]) < spec.min_shift:
            continue
        if any(np.linalg.norm(xy - o) < spec.clearance for o in others):
            continue
        return xy
    raise GocError(
        f"relocate: no spot for {name!r} in region {spec.region.tolist()} [m] at least "
        f"{spec.min_shift} m from it, {spec.clearance} m clear of the other bodies and in "
        f"some agent's reach after {TRIES} draws; widen the region or lower the distances"
    )


def choose(
    draws: Draws,
    params: Mapping[str, Any],
    centres: Mapping[str, np.ndarray],
    start: Mapping[str, np.ndarray],
    held: set[str],
    agents: Sequence[Agent],
    keep_clear: Sequence[np.ndarray] = (),
) -> tuple[str, np.ndarray] | None:
    """The body a ``relocate`` disturbance moves and its new ``(x, y)`` [m].

    Args:
        draws: The episode's generators.
        params: The disturbance's parameters (:data:`PARAMETERS`).
        centres: Body name -> ``(3,)`` centre now [m].
        start: Body name -> ``(3,)`` centre where the episode put it [m].
        held: The bodies a gripper holds.
        agents: The task's agents (their bases and reaches).
        keep_clear: Further points to stay clear of (fixed keypoints) [m].

    Returns:
        ``(name, xy)``, or ``None`` when no ``object`` is given and no body is untouched.

    Raises:
        ConfigError: Bad parameters or an unknown ``object``.
        GocError: No spot meets the conditions.
    """
    spec = Relocation.from_params(
        params.get("region"), params.get("min_shift"), params.get("clearance")
    )
    movable = untouched(centres, start, held)
    name = pick_body(draws.pick, movable, params.get("object"), list(centres))
    if name is None:
        return None
    return name, draw_spot(draws.spot, name, centres, agents, spec, keep_clear)

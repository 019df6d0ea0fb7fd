"""Where an agent's gripper can get to: its reachable set, as a world knows it.

A :class:`Workspace` is the intersection of a spherical shell and an optional axis-aligned
box, both in the world frame:

- shell: ``r_min <= |p - c| <= r_max`` around the centre ``c`` [m] (an arm's shoulder; a
  shell without a hole has ``r_min = 0``, without an outer bound ``r_max = inf``);
- box: ``lower <= p <= upper`` per axis [m] (an entry may be infinite).

A world gives one per agent after its reset (:attr:`goc_framework.interfaces.world.World.
workspaces`); a world that gives one promises that its agent can hold its gripper, in the
orientation the world grasps with, at every point of it. The planner keeps every waypoint
inside (the shell as two constraint rows with Jacobians, the box as bounds on the
waypoint), and a task that pins a point outside every allowed agent's workspace is
infeasible (see ``docs/how-it-works.md``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from goc_framework.errors import GocError


def _vec3(value: np.ndarray | None, what: str, fill: float) -> np.ndarray:
    """``value`` as a ``(3,)`` float array, ``fill`` everywhere when ``None``."""
    if value is None:
        return np.full(3, fill)
    out = np.asarray(value, dtype=float).reshape(-1)
    if out.shape != (3,) or np.any(np.isnan(out)):
        raise GocError(f"workspace {what} must be 3 numbers [m], got {value!r}")
    return out


@dataclass(frozen=True)
class Workspace:
    """A reachable set ``{p : r_min <= |p - c| <= r_max, lower <= p <= upper}`` [m].

    Attributes:
        centre: ``(3,)`` centre ``c`` of the shell [m].
        r_min: Inner radius of the shell [m], ``>= 0`` (0: no hole).
        r_max: Outer radius of the shell [m], ``> r_min`` (``inf``: no outer bound).
        lower: ``(3,)`` lower corner of the box [m] (``-inf`` entries: unbounded), or
            ``None`` for no lower bound.
        upper: ``(3,)`` upper corner of the box [m] (``inf`` entries: unbounded), or
            ``None`` for no upper bound.

    Raises:
        GocError: A field that is not 3 numbers, radii out of order or negative, or a box
            whose lower corner is above its upper corner on some axis.
    """

    centre: np.ndarray = field(default_factory=lambda: np.zeros(3))
    r_min: float = 0.0
    r_max: float = float("inf")
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", _vec3(self.centre, "centre", 0.0))
        if not np.all(np.isfinite(self.centre)):
            raise GocError(f"workspace centre must be finite [m], got {self.centre}")
        r_min, r_max = float(self.r_min), float(self.r_max)
        if not (np.isfinite(r_min) and 0.0 <= r_min < r_max):
            raise GocError(
                f"workspace radii must satisfy 0 <= r_min < r_max [m], got {r_min}, {r_max}"
            )
        object.__setattr__(self, "r_min", r_min)
        object.__setattr__(self, "r_max", r_max)
        if self.lower is not None:
            object.__setattr__(self, "lower", _vec3(self.lower, "lower", -np.inf))
        if self.upper is not None:
            object.__setattr__(self, "upper", _vec3(self.upper, "upper", np.inf))
        lo, hi = self.box
        if np.any(lo > hi):
            raise GocError(f"workspace box has lower {lo} above upper {hi} [m]")

    @property
    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)``, each ``(3,)`` [m], infinite where unbounded."""
        lo = np.full(3, -np.inf) if self.lower is None else self.lower
        hi = np.full(3, np.inf) if self.upper is None else self.upper
        return lo, hi

    @property
    def has_shell(self) -> bool:
        """Whether the shell bounds anything (``r_min > 0`` or a finite ``r_max``)."""
        return self.r_min > 0.0 or bool(np.isfinite(self.r_max))

    def shell_value(self, p: np.ndarray) -> np.ndarray:
        """``(r_min - |p - c|, |p - c| - r_max)`` [m]: both ``<= 0`` inside the shell."""
        r = float(np.linalg.norm(np.asarray(p, float)[:3] - self.centre))
        return np.array([self.r_min - r, r - self.r_max])

    def excess(self, p: np.ndarray) -> float:
        """How far [m] ``p`` lies outside (0 inside): the largest shell or box violation."""
        q = np.asarray(p, dtype=float)[:3]
        lo, hi = self.box
        box = float(np.max(np.concatenate([lo - q, q - hi]), initial=0.0))
        shell = float(np.max(self.shell_value(q), initial=0.0)) if self.has_shell else 0.0
        return max(box, shell, 0.0)

    def contains(self, p: np.ndarray, slack: float = 0.0) -> bool:
        """Whether ``p`` lies inside, or within ``slack`` [m] of it."""
        return self.excess(p) <= slack

    def project(self, p: np.ndarray) -> np.ndarray:
        """A point of the workspace near ``p`` [m] (for initial guesses; not the nearest).

        ``p`` clipped to the box, moved radially into ``[r_min, r_max]`` (along ``+x`` from
        the centre when it is the centre), and clipped to the box again.
        """
        lo, hi = self.box
        q = np.clip(np.asarray(p, dtype=float)[:3], lo, hi)
        d = q - self.centre
        r = float(np.linalg.norm(d))
        u = d / r if r > 1e-9 else np.array([1.0, 0.0, 0.0])
        if self.has_shell:
            q = self.centre + u * float(np.clip(r, self.r_min, self.r_max))
        return np.clip(q, lo, hi)

    def describe(self) -> str:
        """A one-line description for messages (centre, radii, box)."""
        c = ", ".join(f"{x:.3f}" for x in self.centre)
        text = f"shell {self.r_min:.3f}..{self.r_max:.3f} m around ({c})"
        lo, hi = self.box
        if np.any(np.isfinite(lo)) or np.any(np.isfinite(hi)):
            text += f", box {np.round(lo, 3).tolist()}..{np.round(hi, 3).tolist()} m"
        return text


__all__ = ["Workspace"]

"""Joint states over time: each joint's samples by header stamp, read at any stamp.

A ``sensor_msgs/JointState`` may name any subset of the joints (one arm per message, a
gripper on its own); each joint keeps its own samples. A position at stamp ``s`` is
interpolated linearly between the joint's samples around ``s``; within ``tolerance`` of
the first or last sample it is that sample; further out the joint is not known at ``s``.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np


@dataclass
class JointSeries:
    """Samples of every joint (see the module docstring).

    Args:
        tolerance: How far past a joint's samples a reading may reach [s].
    """

    tolerance: float = 0.05
    rows: dict[str, list[tuple[int, float, float]]] = field(
        default_factory=lambda: defaultdict(list)
    )
    _arrays: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)

    def add(
        self, stamp: int, names: Iterable[str], pos: Iterable[float], vel: Iterable[float]
    ) -> None:
        """Take one message's joints at ``stamp`` [ns] (``vel`` NaN: not given)."""
        for name, p, v in zip(names, pos, vel, strict=True):
            self.rows[str(name)].append((int(stamp), float(p), float(v)))
        self._arrays.clear()

    def drop_before(self, stamp: int) -> None:
        """Forget every joint's samples stamped before ``stamp`` [ns], keeping its newest.

        A live source's series grows with every message; what lies before anything it will
        still read is dropped.
        """
        for name, rows in self.rows.items():
            kept = [r for r in rows if r[0] >= stamp]
            if len(kept) < len(rows):
                self.rows[name] = kept or [max(rows, key=lambda r: r[0])]
        self._arrays.clear()

    def names(self) -> list[str]:
        """Every joint seen, sorted."""
        return sorted(self.rows)

    def _array(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if name not in self._arrays:
            rows = sorted(self.rows[name], key=lambda r: r[0])
            a = np.array(rows, dtype=float).reshape(-1, 3)
            self._arrays[name] = (np.array([r[0] for r in rows], np.int64), a[:, 1], a[:, 2])
        return self._arrays[name]

    def at(self, name: str, stamp: int) -> tuple[float, float] | None:
        """``(position, velocity)`` of joint ``name`` at ``stamp`` [ns]; ``None``: not known.

        An exact sample is returned as recorded (bit for bit).
        """
        if name not in self.rows:
            return None
        stamps, pos, vel = self._array(name)
        tol = round(self.tolerance * 1e9)
        if stamp < stamps[0] - tol or stamp > stamps[-1] + tol:
            return None
        k = int(np.searchsorted(stamps, stamp))
        if k < len(stamps) and stamps[k] == stamp:
            return float(pos[k]), float(vel[k])
        x = float(stamp)
        return float(np.interp(x, stamps, pos)), float(np.interp(x, stamps, vel))

    def positions(self, names: Iterable[str], stamp: int) -> dict[str, float]:
        """The positions of those of ``names`` known at ``stamp`` [ns]."""
        out = {}
        for name in names:
            got = self.at(name, stamp)
            if got is not None:
                out[name] = got[0]
        return out

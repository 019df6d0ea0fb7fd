"""Pairing one camera's colour and depth frames by header stamp (approximate time).

A driver stamps the colour and the depth image of one instant with header stamps a few
milliseconds apart and logs them in either order; a frame of either stream can be missing.
Frames are paired by header stamp, never by their position in the log: colour frame ``i``
(stamp ``c_i``) and depth frame ``j`` (stamp ``d_j``) pair when ``|c_i - d_j| <= slop`` and
neither has a nearer partner. Pairs are taken greedily in order of ``|c_i - d_j|``, each
frame at most once, so a dropped colour frame leaves its depth frame unpaired instead of
shifting every later pair by one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Pairing:
    """The pairs of one camera's two streams.

    Attributes:
        pairs: ``(i, j)`` index pairs (colour ``i``, depth ``j``), in order of ``i``.
        lone_first: Indices of first-stream frames without a partner.
        lone_second: Indices of second-stream frames without a partner.
    """

    pairs: tuple[tuple[int, int], ...]
    lone_first: tuple[int, ...]
    lone_second: tuple[int, ...]


def pair_by_stamp(first: Sequence[int], second: Sequence[int], slop_ns: int) -> Pairing:
    """Pair two streams of header stamps [ns] within ``slop_ns`` (see the module docstring).

    Args:
        first: Stamps of the first stream (colour) [ns], in log order.
        second: Stamps of the second stream (depth) [ns], in log order.
        slop_ns: Largest stamp difference of a pair [ns].

    Returns:
        The pairs and the frames left without a partner.
    """
    a = np.asarray(first, dtype=np.int64)
    b = np.asarray(second, dtype=np.int64)
    order_b = np.argsort(b, kind="stable")
    sorted_b = b[order_b]
    candidates: list[tuple[int, int, int]] = []
    for i, stamp in enumerate(a):
        lo = int(np.searchsorted(sorted_b, stamp - slop_ns, side="left"))
        hi = int(np.searchsorted(sorted_b, stamp + slop_ns, side="right"))
        candidates += [
            (abs(int(sorted_b[k]) - int(stamp)), i, int(order_b[k])) for k in range(lo, hi)
        ]
    used_a: set[int] = set()
    used_b: set[int] = set()
    pairs = []
    for _, i, j in sorted(candidates):
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            pairs.append((i, j))
    return Pairing(
        tuple(sorted(pairs)),
        tuple(i for i in range(len(a)) if i not in used_a),
        tuple(j for j in range(len(b)) if j not in used_b),
    )


def nearest_within(stamps: Sequence[int], at: int, slop_ns: int) -> int | None:
    """The index of the stamp nearest ``at`` within ``slop_ns`` [ns] (``None``: none is)."""
    s = np.asarray(stamps, dtype=np.int64)
    if not s.size:
        return None
    k = int(np.argmin(np.abs(s - at)))
    return k if abs(int(s[k]) - at) <= slop_ns else None


def latest_at(stamps: Sequence[int], at: int) -> int | None:
    """The index of the last stamp at or before ``at`` [ns] in sorted ``stamps`` (``None``)."""
    k = int(np.searchsorted(np.asarray(stamps, dtype=np.int64), at, side="right")) - 1
    return k if k >= 0 else None

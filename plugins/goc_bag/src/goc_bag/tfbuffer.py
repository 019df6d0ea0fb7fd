"""A bag's transform tree over time: ``/tf`` and ``/tf_static`` as a tf2 buffer holds them.

Every ``geometry_msgs/TransformStamped`` gives the pose ``[R | t]`` of its ``child_frame_id``
in its ``header.frame_id`` at its header stamp. :class:`TfBuffer` collects them and answers
the pose of any frame in any other along the tree, at any time, through
:class:`pytransform3d.transform_manager.TemporalTransformManager` (screw-linear interpolation
between the samples of each edge). Like tf2 it does not extrapolate: an edge sampled over
``[t_a, t_b]`` answers at ``t`` only within ``[t_a - tolerance, t_b + tolerance]`` (clipped to
its first or last sample there); a static edge answers at every time.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np
from pytransform3d.transform_manager import (
    NumpyTimeseriesTransform,
    StaticTransform,
    TemporalTransformManager,
)

from goc_bag import messages as msg
from goc_framework.errors import GocError, choices

MAX_DEPTH = 64
"""Longest chain of frames a lookup follows (a tree deeper than this is refused)."""


@dataclass
class TfBuffer:
    """Transforms collected from a bag (see the module docstring).

    Args:
        t0: Stamp [ns] that time ``0`` stands for (sample times are ``(stamp - t0) 1e-9``).
        tolerance: How far past an edge's samples a lookup may reach [s].
    """

    t0: int = 0
    tolerance: float = 0.05
    parents: dict[str, str] = field(default_factory=dict)
    samples: dict[str, list[tuple[int, np.ndarray]]] = field(
        default_factory=lambda: defaultdict(list)
    )
    static: dict[str, np.ndarray] = field(default_factory=dict)
    _tm: TemporalTransformManager | None = None
    _ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    _by_stamp: dict[str, dict[int, np.ndarray]] = field(default_factory=dict)

    def add(self, tf: object, static: bool) -> None:
        """Take one ``TransformStamped``.

        Raises:
            GocError: The frame already has another parent (a tf tree has one per frame).
        """
        child, parent = str(tf.child_frame_id), str(tf.header.frame_id)  # type: ignore[attr-defined]
        known = self.parents.setdefault(child, parent)
        if known != parent:
            raise GocError(
                f"tf frame {child!r} has two parents, {known!r} and {parent!r}; a tf tree has one"
            )
        if child == parent:
            raise GocError(f"tf frame {child!r} is its own parent")
        pose = msg.pose(tf)
        if static:
            self.static[child] = pose
        else:
            self.samples[child].append((msg.stamp_ns(tf), pose))
        self._tm = None
        self._by_stamp.pop(child, None)

    def drop_before(self, stamp: int) -> None:
        """Forget the samples of every moving edge stamped before ``stamp`` [ns].

        Each edge keeps its newest sample (a live source's buffer grows with every message).
        """
        for child, rows in self.samples.items():
            kept = [r for r in rows if r[0] >= stamp]
            if len(kept) < len(rows):
                self.samples[child] = kept or [max(rows, key=lambda r: r[0])]
                self._by_stamp.pop(child, None)
                self._tm = None

    def frames(self) -> list[str]:
        """Every frame the buffer knows, sorted."""
        return sorted(set(self.parents) | set(self.parents.values()))

    def chain(self, frame: str) -> list[str]:
        """``frame`` and its ancestors up to the root of its tree.

        Raises:
            GocError: A cycle, or a chain deeper than :data:`MAX_DEPTH`.
        """
        out = [frame]
        while out[-1] in self.parents:
            out.append(self.parents[out[-1]])
            if len(out) > MAX_DEPTH or out[-1] in out[:-1]:
                raise GocError(f"tf frame {frame!r}: its chain of parents loops or is too deep")
        return out

    def _manager(self) -> TemporalTransformManager:
        if self._tm is not None:
            return self._tm
        tm = TemporalTransformManager(check=False)
        self._ranges = {}
        for child, pose in self.static.items():
            tm.add_transform(child, self.parents[child], StaticTransform(_matrix(pose)))
        for child, rows in self.samples.items():
            if child in self.static:
                continue
            rows = sorted(rows, key=lambda r: r[0])
            times = np.array([(s - self.t0) * 1e-9 for s, _ in rows])
            if len(rows) == 1 or times[-1] == times[0]:
                tm.add_transform(child, self.parents[child], StaticTransform(_matrix(rows[-1][1])))
            else:
                pqs = _same_hemisphere(np.array([_pq(p) for _, p in rows]))
                series = NumpyTimeseriesTransform(times, pqs, time_clipping=True)
                tm.add_transform(child, self.parents[child], series)
            self._ranges[child] = (float(times[0]), float(times[-1]))
        self._tm = tm
        return tm

    def lookup(self, target: str, frame: str, stamp: int) -> np.ndarray:
        """The pose ``[R | t]`` (3, 4) of ``frame`` in ``target`` at ``stamp`` [ns].

        Raises:
            GocError: No chain of transforms joins the two frames, or one of its edges has no
                sample within :attr:`tolerance` of ``stamp``.
        """
        if frame == target:
            return np.hstack([np.eye(3), np.zeros((3, 1))])
        up, down = self.chain(frame), self.chain(target)
        if up[-1] != down[-1]:
            raise GocError(
                f"no chain of tf transforms joins {target!r} and {frame!r} "
                f"({frame!r} hangs from {up[-1]!r}, {target!r} from {down[-1]!r}); "
                f"frames: {choices(self.frames()) if self.parents else 'none'}"
            )
        edges = set(up[:-1]) ^ set(down[:-1])
        exact = self._exact(target, up, down, edges, stamp)
        if exact is not None:
            return exact
        tm = self._manager()
        t = (stamp - self.t0) * 1e-9
        for child in [c for c in up[:-1] + down[:-1] if c in edges]:  # nearest first
            lo, hi = self._ranges.get(child, (-np.inf, np.inf))
            if not lo - self.tolerance <= t <= hi + self.tolerance:
                raise GocError(
                    f"tf has no transform of {child!r} in {self.parents[child]!r} within "
                    f"{self.tolerance:g} s of t = {t:.3f} s (its samples span {lo:.3f}..{hi:.3f} s)"
                )
        a2b = tm.get_transform_at_time(frame, target, t)
        return np.asarray(a2b, float)[:3, :]

    def _exact(
        self, target: str, up: list[str], down: list[str], edges: set[str], stamp: int
    ) -> np.ndarray | None:
        """The pose composed from samples taken exactly at ``stamp`` (``None``: not all are).

        A bag whose transforms share the images' stamps reads back bit for bit; the rest
        is interpolated.
        """
        poses = {}
        for child in edges:
            pose = self.static.get(child)
            if pose is None:
                pose = self._at(child, stamp)
            if pose is None:
                return None
            poses[child] = pose
        frame_in_root = _compose([poses[c] for c in up if c in edges])
        target_in_root = _compose([poses[c] for c in down if c in edges])
        r, t = target_in_root[:, :3], target_in_root[:, 3]
        inv = np.hstack([r.T, (-r.T @ t)[:, None]])
        return frame_in_root if target == down[-1] else _product(inv, frame_in_root)

    def _at(self, child: str, stamp: int) -> np.ndarray | None:
        if child not in self._by_stamp:
            self._by_stamp[child] = dict(self.samples.get(child, []))
        return self._by_stamp[child].get(stamp)


def camera_extrinsic(tf: TfBuffer, world: str, frame: str, camera: str, stamp: int) -> np.ndarray:
    """The extrinsic ``[R^T | -R^T t]`` (world -> camera) of optical ``frame`` at ``stamp``.

    ``[R | t]`` is the frame's pose in ``world`` on tf.

    Raises:
        GocError: No chain of transforms joins them there (naming the camera and frame).
    """
    try:
        pose = tf.lookup(world, frame, stamp)
    except GocError as exc:
        raise GocError(
            f"camera {camera!r} has no pose: no chain of tf_static or tf transforms from {world!r} "
            f"to its frame {frame!r} ({exc})"
        ) from None
    r, t = pose[:, :3], pose[:, 3]
    return np.hstack([r.T, (-r.T @ t)[:, None]])


def _matrix(pose: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :] = pose
    return out


def _pq(pose: np.ndarray) -> np.ndarray:
    """``(x, y, z, qw, qx, qy, qz)`` of ``[R | t]`` (pytransform3d's position-quaternion)."""
    qx, qy, qz, qw = msg.quaternion(pose[:, :3])
    return np.array([*pose[:, 3], qw, qx, qy, qz])


def _same_hemisphere(pqs: np.ndarray) -> np.ndarray:
    """``pqs`` with each quaternion's sign flipped to the previous one's side (``q ~ -q``)."""
    out = pqs.copy()
    for k in range(1, len(out)):
        if float(out[k, 3:] @ out[k - 1, 3:]) < 0.0:
            out[k, 3:] *= -1.0
    return out


def _product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``[R_a R_b | R_a t_b + t_a]``: pose ``b`` expressed through pose ``a``."""
    return np.hstack([a[:, :3] @ b[:, :3], (a[:, :3] @ b[:, 3] + a[:, 3])[:, None]])


def _compose(chain: list[np.ndarray]) -> np.ndarray:
    """The pose of the first frame of ``chain`` (child-first poses) in its last parent."""
    out = np.hstack([np.eye(3), np.zeros((3, 1))])
    for pose in chain:
        out = _product(pose, out)
    return out

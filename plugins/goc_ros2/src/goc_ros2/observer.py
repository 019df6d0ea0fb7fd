"""Observations of a live ROS 2 cell, built from its messages as they arrive.

The same message layer a replay reads a bag with (:mod:`goc_bag`), fed from the wire: ``/tf``
and ``/tf_static`` into a :class:`~goc_bag.tfbuffer.TfBuffer`, ``/joint_states`` into a
:class:`~goc_bag.series.JointSeries`, the agents' states through an
:class:`~goc_bag.arm_state.ArmReader` (the project's ``{agent}/x..`` joints or
``{agent}/tool`` frames, or a real arm's :class:`~goc_bag.arms.ArmSpec`), camera images
through :mod:`goc_bag.images` (raw ``Image`` or ``CompressedImage`` on the image_transport
suffixes, undistorted by the ``CameraInfo``).

A *frame set* is the basis of one observation, at the stamp ``s`` of its reference camera's
(the first camera by name) colour frame:

- per camera a colour and a depth frame paired by header stamp within ``slop``
  (:func:`~goc_bag.sync.pair_by_stamp`; a frame without a partner is not used), the other
  cameras' latest pair stamped within ``[s - window, s + slop]``;
- every camera's ``CameraInfo`` and its optical frame's pose in the world frame on tf at
  ``s``;
- every agent's state at ``s``: joint states and transforms are read at ``s`` no further
  than ``slop`` past their samples, so a state a frame period old never stands for ``s``;
- where the cell publishes true keypoints (a simulated cell's ``/goc/keypoints``:
  :attr:`Observer.truth_expected`), those stamped within ``slop`` of ``s``.

Without cameras a frame set is a ``joint_states`` message's stamp (else a ``tf`` message's).
A frame set completes when the last of these messages arrives; that message's receive time
(the latest among the set's images and the state messages stamped within ``slop`` of ``s``)
is :attr:`FrameSet.complete_ns`, the start of the observation-to-command latency.
"""

from __future__ import annotations

import logging
from collections import Counter, deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from goc_bag import images
from goc_bag import messages as msg
from goc_bag.arm_state import ArmReader, differenced
from goc_bag.arms import ArmSpec
from goc_bag.series import JointSeries
from goc_bag.sync import nearest_within, pair_by_stamp
from goc_bag.tfbuffer import TfBuffer, camera_extrinsic
from goc_bag.topics import Topics

from goc_framework.errors import GocError, choices

log = logging.getLogger(__name__)

SENSOR, RELIABLE, LATCHED = "sensor", "reliable", "latched"
"""The QoS profiles of :class:`goc_ros2.dds.Bus`."""
COMPRESSED = {"color": "/compressed", "depth": "/compressedDepth"}
"""image_transport's topic suffixes of compressed colour and depth images."""
IMAGE_KEYS = ("color", "depth", "segmentation")
"""A camera's image streams (``segmentation``: a simulated cell's object ids, optional)."""
KEEP = 64
"""Frames kept per image topic until used (older ones are dropped and counted skipped)."""
HISTORY_NS = 250_000_000
"""Joint states and transforms kept before the last frame set used [ns] (later frame sets
are newer: what lies further back is never read again)."""


@dataclass(frozen=True)
class Received:
    """One message off the wire.

    Attributes:
        stamp: Its header stamp [ns] (0 for a message without a header).
        message: The message (a rosbags typestore object).
        received: When it was taken off the wire, monotonic [ns].
    """

    stamp: int
    message: Any
    received: int


Images = dict[str, tuple[Received, Received]]
"""Camera -> its ``(colour, depth)`` frames."""


@dataclass(frozen=True)
class FrameSet:
    """What one observation is built from (see the module docstring).

    Attributes:
        stamp: The reference stamp ``s`` [ns].
        images: Camera -> its ``(colour, depth)`` frames.
        complete_ns: Receive time of the message that completed the set, monotonic [ns].
        skipped: Complete or not, how many newer-than-the-last-used sets of the reference
            camera are older than this one (never to be used).
    """

    stamp: int
    images: Images
    complete_ns: int
    skipped: int = 0


@dataclass
class Snapshot:
    """An observation before episode time: what the cell showed at a frame set's stamp.

    Attributes:
        stamp: Header stamp [ns].
        q: ``(M, 4)`` configurations.
        qd: ``(M, 4)`` velocities (NaN where the cell gave none).
        closed: ``(M,)`` gripper states.
        rotations: ``(M, 3, 3)`` tool orientations where the cell shows them (whether an
            observation gives them is :attr:`Observer.rotations`), or ``None``.
        frames: ``{"cameras": {name: {rgb, depth, intrinsic, extrinsic}}, "objects": ...}``.
        keypoints: True keypoints the cell published at or before the stamp (a simulated
            cell's), else empty.
        complete_ns: See :attr:`FrameSet.complete_ns`.
    """

    stamp: int
    q: np.ndarray
    qd: np.ndarray
    closed: np.ndarray
    rotations: np.ndarray | None
    frames: dict[str, Any]
    keypoints: dict[str, np.ndarray]
    complete_ns: int


@dataclass(frozen=True)
class Wanted:
    """One subscription the observer needs: ``(topic, message type, QoS)``."""

    topic: str
    msgtype: str
    qos: str


class CameraStream:
    """One camera's messages: colour and depth frames until used, its latest ``CameraInfo``.

    Args:
        name: The camera's name (its ``{camera}`` in the topic templates).
        topics: The topic names.
    """

    def __init__(self, name: str, topics: Topics) -> None:
        self.name = name
        self.topics = {
            "color": topics.camera("color", name),
            "depth": topics.camera("depth", name),
            "camera_info": topics.camera("camera_info", name),
            "segmentation": topics.camera("segmentation", name),
        }
        self.frames: dict[str, deque[Received]] = {k: deque() for k in IMAGE_KEYS}
        self.info: Received | None = None
        self.counts: Counter[str] = Counter()
        self.dropped = 0

    def wanted(self) -> list[Wanted]:
        """Its subscriptions: colour and depth (raw, compressed), info, segmentation."""
        out = []
        for key in ("color", "depth"):
            out.append(Wanted(self.topics[key], msg.IMAGE, SENSOR))
            out.append(Wanted(self.topics[key] + COMPRESSED[key], msg.COMPRESSED_IMAGE, SENSOR))
        out.append(Wanted(self.topics["camera_info"], msg.CAMERA_INFO, SENSOR))
        out.append(Wanted(self.topics["segmentation"], msg.IMAGE, SENSOR))
        return out

    def take(self, key: str, item: Received) -> None:
        """File a frame (``color``, ``depth``, ``segmentation``) or the camera info."""
        self.counts[key] += 1
        if key == "camera_info":
            self.info = item
            return
        frames = self.frames[key]
        frames.append(item)
        while len(frames) > KEEP:
            frames.popleft()
            self.dropped += key == "color"

    def pairs(self, slop_ns: int) -> list[tuple[int, Received, Received]]:
        """``(colour stamp, colour, depth)`` of the frames paired by stamp, oldest first."""
        color, depth = list(self.frames["color"]), list(self.frames["depth"])
        pairing = pair_by_stamp([c.stamp for c in color], [d.stamp for d in depth], slop_ns)
        return sorted(((color[i].stamp, color[i], depth[j]) for i, j in pairing.pairs), key=_first)

    def segmentation(self, stamp: int, slop_ns: int) -> np.ndarray | None:
        """The object ids of the segmentation frame nearest ``stamp`` within ``slop_ns``."""
        frames = list(self.frames["segmentation"])
        k = nearest_within([f.stamp for f in frames], stamp, slop_ns)
        return None if k is None else msg.image_array(frames[k].message).astype(int)

    def drop_before(self, stamp: int) -> None:
        """Forget the frames stamped before ``stamp`` [ns] (never to be used)."""
        for frames in self.frames.values():
            while frames and frames[0].stamp < stamp:
                frames.popleft()

    def model(self) -> images.CameraModel:
        """The camera model of its latest ``CameraInfo``.

        Raises:
            GocError: None arrived, or it is unusable (naming the topic).
        """
        if self.info is None:
            raise GocError(f"camera {self.name!r}: no CameraInfo on {self.topics['camera_info']}")
        try:
            return images.camera_model(self.info.message)
        except GocError as exc:
            raise GocError(f"camera {self.name!r} ({self.topics['camera_info']}): {exc}") from None


def _first(item: tuple[int, Received, Received]) -> int:
    return item[0]


class Observer:
    """Frame sets and observations from a cell's messages (see the module docstring).

    It is the :class:`~goc_bag.arm_state.ArmSource` of its :class:`ArmReader` (``agents``,
    ``joints``, ``tf``, ``topics``, ``path``).

    Args:
        topics: Sensor topic names and frame ids.
        agents: Agent names, in the planner's order.
        specs: Agent -> its arm (agents without one: the project's joints or tool frames).
        cameras: The cameras' names (more can be added with :meth:`add_camera`).
        slop: Largest stamp difference of a colour and a depth frame that pair, and how far
            past their samples joint states and transforms are read [s].
        window: How much older than the reference frame another camera's pair may be [s].
        objects: Object name -> ``{id, half}`` for the frames' ``objects``.
        tool_rotations: Whether observations give the tools' orientations (``None``: when
            every agent has an arm spec, whose tf and URDF carry them).
        name: What the messages come from, for error messages.
    """

    def __init__(
        self,
        topics: Topics,
        agents: Sequence[str],
        specs: Mapping[str, ArmSpec],
        cameras: Sequence[str] = (),
        slop: float = 0.015,
        window: float = 0.05,
        objects: Mapping[str, Any] | None = None,
        tool_rotations: bool | None = None,
        name: str = "ros2 cell",
    ) -> None:
        self.topics, self.agents, self.specs = topics, list(agents), dict(specs)
        self.path: Path | str = name
        self.slop_ns, self.window_ns = round(slop * 1e9), round(window * 1e9)
        self.joints = JointSeries(tolerance=slop)
        self.tf = TfBuffer(tolerance=slop)
        self.cameras: dict[str, CameraStream] = {}
        self.objects = _objects(objects or {})
        self.rotations = bool(specs) if tool_rotations is None else bool(tool_rotations)
        self.arms: ArmReader | None = None
        self.states: deque[tuple[int, int]] = deque(maxlen=4 * KEEP)
        self.keypoints: deque[tuple[int, dict[str, np.ndarray]]] = deque(maxlen=KEEP)
        self.counts: Counter[str] = Counter()
        self.truth_expected = False
        """Whether a publisher of true keypoints is matched (their frame sets need them)."""
        self._routes: dict[str, tuple[str, str]] = {}
        self._prev: tuple[float, np.ndarray] | None = None
        self._stamp0: int | None = None
        for camera in cameras:
            self.add_camera(camera)

    # -- subscriptions --------------------------------------------------------------------
    def wanted(self) -> list[Wanted]:
        """Every subscription the observer needs (cameras' included)."""
        t = self.topics
        out = [
            Wanted(t.joint_states, msg.JOINT_STATE, RELIABLE),
            Wanted(t.tf, msg.TF, RELIABLE),
            Wanted(t.tf_static, msg.TF, LATCHED),
            Wanted(t.keypoints, msg.TF, RELIABLE),
        ]
        return out + [w for c in self.cameras.values() for w in c.wanted()]

    def add_camera(self, name: str) -> list[Wanted]:
        """Add a camera; return its subscriptions (none when it is known already)."""
        if name in self.cameras:
            return []
        stream = self.cameras[name] = CameraStream(name, self.topics)
        for key, topic in stream.topics.items():
            self._routes[topic] = (name, key)
            if key in COMPRESSED:
                self._routes[topic + COMPRESSED[key]] = (name, key)
        return stream.wanted()

    # -- taking messages ------------------------------------------------------------------
    def feed(self, topic: str, message: Any, received: int) -> None:
        """File one message taken off ``topic`` at ``received`` (monotonic [ns]).

        Raises:
            GocError: A message the observer cannot file (a second parent of a tf frame,
                joint names and positions of different lengths), naming the topic.
        """
        self.counts[topic] += 1
        stamp = msg.stamp_ns(message) if hasattr(message, "header") else 0
        try:
            self._file(topic, Received(stamp, message, received))
        except GocError as exc:
            raise GocError(f"{self.path}: {topic}: {exc}") from None
        except (AttributeError, IndexError, TypeError, ValueError) as exc:
            raise GocError(
                f"{self.path}: a message on {topic} is malformed ({type(exc).__name__}: {exc})"
            ) from None

    def _file(self, topic: str, item: Received) -> None:
        t, m = self.topics, item.message
        if topic in self._routes:
            camera, key = self._routes[topic]
            self.cameras[camera].take(key, item)
        elif topic in (t.tf, t.tf_static):
            for tf in m.transforms:
                self.tf.add(tf, static=topic == t.tf_static)
            if topic == t.tf and len(m.transforms):
                self.states.append((msg.stamp_ns(m.transforms[0]), item.received))
        elif topic == t.joint_states:
            names = list(m.name)
            if len(m.position) != len(names):
                raise ValueError(f"{len(names)} names but {len(m.position)} positions")
            vel = list(m.velocity) if len(m.velocity) == len(names) else [np.nan] * len(names)
            self.joints.add(item.stamp, names, m.position, vel)
            self.states.append((item.stamp, item.received))
        elif topic == t.keypoints:
            points = {str(tf.child_frame_id): msg.pose(tf)[:, 3] for tf in m.transforms}
            stamp = msg.stamp_ns(m.transforms[0]) if len(m.transforms) else 0
            self.keypoints.append((stamp, points))
        self._forget()

    def _forget(self) -> None:
        if self.arms is not None:
            self.arms.forget()

    # -- frame sets -----------------------------------------------------------------------
    def newest(self, after: int | None) -> FrameSet | None:
        """The newest complete frame set stamped after ``after`` [ns] (``None``: any).

        Returns:
            It, with the number of newer-than-``after`` reference frames older than it
            (:attr:`FrameSet.skipped`), or ``None`` when there is none yet.
        """
        floor = -1 if after is None else after
        candidates: list[tuple[int, Images | None]]
        if not self.cameras:
            stamps = sorted({s for s, _ in self.states if s > floor})
            candidates = [(s, {}) for s in stamps]
        else:
            candidates = self._camera_candidates(floor)
        for k in range(len(candidates) - 1, -1, -1):
            stamp, chosen = candidates[k]
            if chosen is not None and self.problem(stamp, chosen) is None:
                return FrameSet(stamp, chosen, self._complete_ns(stamp, chosen), k)
        return None

    def _camera_candidates(self, floor: int) -> list[tuple[int, Images | None]]:
        """The reference camera's pairs after ``floor``, each with the other cameras'.

        ``None`` in place of the images: another camera has no pair near the stamp.
        """
        names = sorted(self.cameras)
        pairs = {n: self.cameras[n].pairs(self.slop_ns) for n in names}
        out: list[tuple[int, Images | None]] = []
        for stamp, color, depth in pairs[names[0]]:
            if stamp > floor:
                out.append((stamp, self._with_others(pairs, names, stamp, (color, depth))))
        return out

    def _with_others(
        self,
        pairs: Mapping[str, list[tuple[int, Received, Received]]],
        names: list[str],
        stamp: int,
        first: tuple[Received, Received],
    ) -> Images | None:
        """The reference pair ``first`` with every other camera's near ``stamp`` (or None)."""
        chosen: Images = {names[0]: first}
        for name in names[1:]:
            pair = self._near(pairs[name], stamp)
            if pair is None:
                return None
            chosen[name] = pair
        return chosen

    def _near(
        self, pairs: list[tuple[int, Received, Received]], stamp: int
    ) -> tuple[Received, Received] | None:
        """The latest pair stamped within ``[stamp - window, stamp + slop]`` (``None``)."""
        near = [(c, d) for s, c, d in pairs if stamp - self.window_ns <= s <= stamp + self.slop_ns]
        return near[-1] if near else None

    def problem(self, stamp: int, chosen: Mapping[str, tuple[Received, Received]]) -> str | None:
        """Why no observation can be built at ``stamp`` from ``chosen`` (``None``: it can)."""
        arms = self._arm_reader()
        if isinstance(arms, str):
            return arms
        why = arms.problem(stamp)
        if why is not None:
            return why
        if self.truth_expected and not self._truth_near(stamp):
            return f"no true keypoints on {self.topics.keypoints} within the slop of this stamp"
        for name in chosen:
            try:
                self._extrinsic(name, stamp)
            except GocError as exc:
                return str(exc)
        return None

    def _arm_reader(self) -> ArmReader | str:
        """The arm reader, made once the cell has shown every agent (else why not)."""
        if self.arms is None:
            try:
                self.arms = ArmReader(self, self.specs)
            except GocError as exc:
                return str(exc)
        return self.arms

    def _complete_ns(self, stamp: int, chosen: Mapping[str, tuple[Received, Received]]) -> int:
        times = [r.received for pair in chosen.values() for r in pair]
        times += [recv for s, recv in self.states if abs(s - stamp) <= self.slop_ns]
        return max(times, default=0)

    # -- observations ---------------------------------------------------------------------
    def build(self, frames: FrameSet) -> Snapshot:
        """The snapshot of a complete frame set; older frames and samples are forgotten.

        Raises:
            GocError: An image that does not decode or fit its camera info, colour and depth
                of different sizes (naming the camera), or a set that is not complete.
        """
        arms = self._arm_reader()
        if isinstance(arms, str):
            raise GocError(arms)
        q, qd, closed, rot = arms.state(frames.stamp)
        cams = {
            name: self._camera(name, frames.stamp, pair) for name, pair in frames.images.items()
        }
        if self._stamp0 is None:
            self._stamp0 = frames.stamp
        t = (frames.stamp - self._stamp0) * 1e-9  # [s] since the first snapshot
        qd, self._prev = differenced(qd, q, t, self._prev), (t, q)
        snap = Snapshot(
            frames.stamp,
            q,
            qd,
            closed,
            rot,
            {"cameras": cams, "objects": self.objects} if self.cameras else {},
            self._truth(frames.stamp),
            frames.complete_ns,
        )
        self._drop_before(frames.stamp)
        return snap

    def _camera(self, name: str, stamp: int, pair: tuple[Received, Received]) -> dict[str, Any]:
        stream = self.cameras[name]
        model = stream.model()
        try:
            rgb, depth = images.aligned(model, pair[0].message, pair[1].message)
        except GocError as exc:
            raise GocError(f"camera {name!r}: {exc}") from None
        cam = {
            "rgb": rgb,
            "depth": depth,
            "intrinsic": model.k,
            "extrinsic": self._extrinsic(name, stamp),
        }
        seg = stream.segmentation(pair[0].stamp, self.slop_ns)
        if seg is not None:
            cam["segmentation"] = seg
        return cam

    def _extrinsic(self, camera: str, stamp: int) -> np.ndarray:
        """World -> camera ``[R | t]`` at ``stamp`` from tf (naming what is missing)."""
        frame = self.cameras[camera].model().frame_id
        return camera_extrinsic(self.tf, self.topics.world_frame, frame, camera, stamp)

    def _truth_near(self, stamp: int) -> bool:
        return any(abs(s - stamp) <= self.slop_ns for s, _ in self.keypoints)

    def _truth(self, stamp: int) -> dict[str, np.ndarray]:
        older = [points for s, points in self.keypoints if s <= stamp + self.slop_ns]
        return dict(older[-1]) if older else {}

    def _drop_before(self, stamp: int) -> None:
        for stream in self.cameras.values():
            stream.drop_before(stamp - self.window_ns)
        self.joints.drop_before(stamp - HISTORY_NS)
        self.tf.drop_before(stamp - HISTORY_NS)
        self._forget()

    # -- reports --------------------------------------------------------------------------
    def missing(self) -> str:
        """What keeps a first observation from being built, for the start-up error."""
        silent = self.silent_topics()
        parts = [f"no message on {choices(silent)}"] if silent else []
        for name in sorted(self.cameras):
            stream = self.cameras[name]
            got = (stream.counts["color"], stream.counts["depth"])
            if all(got) and not stream.pairs(self.slop_ns):
                parts.append(
                    f"camera {name!r}: {got[0]} colour and {got[1]} depth frame(s), none "
                    f"paired by header stamp within {self.slop_ns * 1e-9:g} s (env.slop)"
                )
        newest = self._newest_any()
        if newest is not None:
            parts.append(f"at the newest frame (stamp {newest[0]}): {newest[1]}")
        return "; ".join(parts) or "nothing arrived"

    def silent_topics(self) -> list[str]:
        """The needed topics nothing arrived on.

        The agents' states come from ``joint_states`` or ``tf``, the cameras' poses from
        ``tf_static`` or ``tf``, a camera's images raw or compressed: a pair is listed when
        neither brought anything.
        """
        t, counts = self.topics, self.counts
        silent = [] if counts[t.joint_states] or counts[t.tf] else [t.joint_states, t.tf]
        if self.cameras and not counts[t.tf_static] and not counts[t.tf]:
            silent.append(t.tf_static)  # the cameras' poses
        for name in sorted(self.cameras):
            stream = self.cameras[name]
            for key in ("color", "depth", "camera_info"):
                if not stream.counts[key]:
                    topic = stream.topics[key]
                    silent.append(
                        f"{topic} (or {topic}{COMPRESSED[key]})" if key in COMPRESSED else topic
                    )
        return silent

    def _newest_any(self) -> tuple[int, str] | None:
        """The newest candidate's stamp and what it lacks (``None``: no candidate)."""
        if self.cameras:
            for stamp, chosen in reversed(self._camera_candidates(-1)):
                if chosen is None:
                    return stamp, "another camera has no frame pair near it"
                why = self.problem(stamp, chosen)
                return stamp, why or "nothing"
            return None
        stamps = sorted(s for s, _ in self.states)
        if not stamps:
            return None
        return stamps[-1], self.problem(stamps[-1], {}) or "nothing"

    def report(self) -> dict[str, Any]:
        """Per camera its colour, depth and camera-info messages and frames dropped unused."""
        return {
            name: {
                "color_frames": s.counts["color"],
                "depth_frames": s.counts["depth"],
                "camera_infos": s.counts["camera_info"],
                "dropped_unused": s.dropped,
            }
            for name, s in sorted(self.cameras.items())
        }


def _objects(data: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """``env.objects``: name -> ``{id: int, half: (3,) array or None}``.

    Raises:
        GocError: An entry that is not ``{id: int, half: [x, y, z] or null}``.
    """
    try:
        return {
            str(n): {
                "id": int(o["id"]),
                "half": None if o.get("half") is None else np.asarray(o["half"], float),
            }
            for n, o in data.items()
        }
    except (AttributeError, KeyError, TypeError, ValueError) as exc:
        raise GocError(
            f"env.objects must map a name to {{id: int, half: [x, y, z] or null}} "
            f"({type(exc).__name__}: {exc})"
        ) from None

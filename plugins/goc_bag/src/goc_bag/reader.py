"""Reading a ROS 2 bag (a rosbag2 directory or an ``.mcap`` file) as a sequence of steps.

Only the topics a replay uses are decoded: per camera its colour image (``Image``, or
``CompressedImage`` on ``<colour topic>/compressed``), depth image (``Image``, or
``compressedDepth`` on ``<depth topic>/compressedDepth``), optional segmentation and
``CameraInfo``; ``joint_states``, ``tf``, ``tf_static`` and the project's own topics (true
keypoints, scene metadata, world time, decisions). Every other topic is skipped and listed
once in the log (a driver's vendor types need no definition); a topic the replay uses that
holds another message type is a :class:`~goc_framework.errors.GocError` naming it.

Time comes from header stamps, never from the order of the log. The bag is read twice: a
first pass reads the small topics whole (transforms into a :class:`~goc_bag.tfbuffer.
TfBuffer`, joint states into a :class:`~goc_bag.series.JointSeries`) and only the header
stamps of the images; each camera's colour and depth frames are then paired by stamp
(:func:`~goc_bag.sync.pair_by_stamp`, within ``slop``). One step per pair of the first
camera (in a bag without cameras, per ``joint_states`` or else ``tf`` message), at the
colour frame's stamp ``s``: the other cameras' latest pairs at or before ``s + slop``, each
agent's state at ``s`` (:mod:`goc_bag.arm_state`), every camera's pose in the world frame at
``s`` on tf (or the scene metadata's exact extrinsic) and the true keypoints at or before
``s``. A step whose state is not known at ``s`` (before the first joint state, a gap in tf)
is dropped and counted. The second pass streams the images and yields the steps.

Episode time is ``t = (s - s_0) 1e-9`` [s] from the first step's stamp ``s_0``, whatever
the epoch of the stamps (a driver's are wall-clock), or the exact world time where the bag
has it. What was dropped or skipped is in :attr:`Bag.report` and the log.

A bag that cannot be used is a :class:`~goc_framework.errors.GocError` naming the bag and
what is wrong, whenever it shows: when it is opened (not a bag, truncated, a used topic of
another message type, malformed scene metadata, a camera without intrinsics or pose, no
step at all) or while its messages are read (a corrupt chunk, a message that does not
decode, an image that does not fit its header).
"""

from __future__ import annotations

import contextlib
import json
import logging
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import Reader

from goc_bag import images
from goc_bag import messages as msg
from goc_bag.arm_state import ArmReader, differenced
from goc_bag.arms import ArmSpec
from goc_bag.series import JointSeries
from goc_bag.sync import latest_at, nearest_within, pair_by_stamp
from goc_bag.tfbuffer import TfBuffer, camera_extrinsic
from goc_bag.topics import Topics
from goc_framework.errors import GocError

log = logging.getLogger(__name__)

COLOR_TYPES = (msg.IMAGE, msg.COMPRESSED_IMAGE)
"""Message types a colour or depth topic may hold."""
COMPRESSED = {"color": "/compressed", "depth": "/compressedDepth"}
"""The image_transport suffixes of compressed colour and depth topics."""


@dataclass
class Step:
    """One recorded observation.

    Attributes:
        stamp: Header stamp [ns].
        t: Episode time [s] (see the module docstring).
        q: ``(M, 4)`` configurations.
        qd: ``(M, 4)`` velocities.
        closed: ``(M,)`` gripper states.
        frames: Camera frames (empty without cameras).
        keypoints: True keypoints [m] (empty without them).
        rotations: ``(M, 3, 3)`` the tools' orientations (``None``: not known, see
            :attr:`Bag.tool_rotations`).
    """

    stamp: int
    t: float
    q: np.ndarray
    qd: np.ndarray
    closed: np.ndarray
    frames: dict[str, Any] = field(default_factory=dict)
    keypoints: dict[str, np.ndarray] = field(default_factory=dict)
    rotations: np.ndarray | None = None


@dataclass(frozen=True)
class Plan:
    """What one step reads: its stamp and, per camera, the log indices of its images."""

    stamp: int
    images: Mapping[str, Mapping[str, int]]


def _open(path: Path) -> Reader:
    """An open rosbags reader, or a GocError naming what is wrong with the path."""
    if not path.exists():
        raise GocError(f"replay.path={path}: no such file or directory")
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise GocError(
                f"replay.path={path}: a directory without metadata.yaml, not a rosbag2 bag"
            )
    elif not path.is_file():
        raise GocError(f"replay.path={path}: not a regular file or a rosbag2 directory")
    elif path.suffix != ".mcap":
        raise GocError(f"replay.path={path}: not an .mcap file or a rosbag2 directory")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # rosbags raises several types for corrupt files
        raise GocError(f"replay.path={path}: not a readable ROS 2 bag ({exc})") from None
    return reader


def header_stamp(raw: bytes) -> int:
    """The header stamp [ns] of a CDR-serialised message that begins with a ``Header``.

    Reads the 8 bytes after the 4-byte encapsulation header (``int32 sec``, ``uint32
    nanosec``) without decoding the rest (an image's pixels).

    Raises:
        ValueError: Fewer than 12 bytes.
    """
    if len(raw) < 12:
        raise ValueError(f"{len(raw)} bytes, too few for a header")
    order = "<" if raw[1] == 1 else ">"
    sec = int(np.frombuffer(raw, dtype=f"{order}i4", count=1, offset=4)[0])
    nsec = int(np.frombuffer(raw, dtype=f"{order}u4", count=1, offset=8)[0])
    return sec * 1_000_000_000 + nsec


class Bag:
    """A recorded bag opened for replay (see the module docstring).

    Args:
        path: rosbag2 directory or ``.mcap`` file.
        topics: Topic names.
        agents: Agent names, in the planner's order.
        objects: Object name -> ``{id, half}`` where the scene metadata has none.
        tool_rotations: Whether the observations give the tools' orientations (``None``:
            what the scene metadata says, else whether ``arms`` read the agents as real
            arms, whose tf and URDF carry them).
        arms: Agent -> how its state is read (:class:`~goc_bag.arms.ArmSpec`); an agent
            without one is read the project's way (``{agent}/x..`` joints, else the
            ``{agent}/tool`` frame).
        slop: Largest header-stamp difference of a colour and a depth frame that pair [s].
        tolerance: How far past its samples a transform or joint is read [s].

    Raises:
        GocError: Missing or unreadable file, a required topic missing (the message lists
            the bag's topics), a camera without intrinsics or pose, no usable step.
    """

    def __init__(
        self,
        path: Path,
        topics: Topics,
        agents: Sequence[str],
        objects: Mapping[str, Any] | None = None,
        tool_rotations: bool | None = None,
        arms: Mapping[str, ArmSpec] | None = None,
        slop: float = 0.015,
        tolerance: float = 0.05,
    ) -> None:
        self.path, self.topics = Path(path), topics
        self.agents = list(agents)
        self.given_rotations = tool_rotations
        self.arm_specs = dict(arms or {})
        self.slop_ns, self.tolerance = round(slop * 1e9), float(tolerance)
        self.report: dict[str, Any] = {}
        self.reader = _open(self.path)
        try:
            self._load(objects)
        except BaseException:
            self.close()
            raise

    # -- opening --------------------------------------------------------------------------
    def _load(self, objects: Mapping[str, Any] | None) -> None:
        """Read the bag's connections, metadata, small topics and image stamps."""
        topics = self.topics
        self.conns = {c.topic: c for c in self.reader.connections}
        for topic, msgtype in self.types().items():
            self.check_type(topic, msgtype)
        self.meta = self._meta()
        self.objects = self._known_objects(objects)
        given = self.given_rotations
        recorded = self.meta.get("tool_rotations", bool(self.arm_specs))
        self.tool_rotations = bool(recorded if given is None else given)
        if topics.joint_states not in self.conns:
            self.require(topics.tf, f"{topics.joint_states} or tf (agent tool frames)")
        self.cameras = self._cameras()
        self._skip_unused()
        self._index()
        self.plans = self._plans()
        self.arms = ArmReader(self, self.arm_specs)
        for camera in self.cameras:
            self._intrinsic(camera)  # every camera has a usable camera info
        self._usable()
        self._warn_optional()

    def types(self) -> dict[str, str]:
        """The message type of every fixed topic this reader uses (cameras' apart)."""
        t = self.topics
        fixed = {t.joint_states: msg.JOINT_STATE, t.tf: msg.TF, t.tf_static: msg.TF}
        fixed |= {t.keypoints: msg.TF, t.scene: msg.STRING, t.decisions: msg.STRING}
        return fixed | {t.world_time: msg.FLOAT64}

    def check_type(self, topic: str, msgtype: str | Sequence[str]) -> None:
        """Raise a GocError when the bag has ``topic`` with another message type."""
        wanted = (msgtype,) if isinstance(msgtype, str) else tuple(msgtype)
        conn = self.conns.get(topic)
        if conn is not None and conn.msgtype not in wanted:
            raise GocError(
                f"{self.path}: topic {topic} holds {conn.msgtype} messages, not "
                f"{' or '.join(wanted)}; the bag has: {self.listing()}"
            )

    def listing(self) -> str:
        """The bag's topics with their types, for error messages."""
        return ", ".join(f"{t} [{c.msgtype}]" for t, c in sorted(self.conns.items())) or "none"

    def require(self, topic: str, what: str) -> None:
        """Raise a GocError naming ``topic`` (and listing the bag's) when it is missing."""
        if topic not in self.conns:
            raise GocError(
                f"{self.path}: {what} topic {topic} missing; the bag has: {self.listing()}"
            )

    def camera_topic(self, key: str, camera: str) -> str:
        """The topic of ``key`` of ``camera`` in this bag (raw, else its compressed form)."""
        raw = self.topics.camera(key, camera)
        compressed = raw + COMPRESSED.get(key, "")
        return compressed if raw not in self.conns and compressed in self.conns else raw

    def _cameras(self) -> list[str]:
        listed = sorted(self.meta.get("cameras", {}))
        found = self.topics.cameras_in([t.removesuffix(COMPRESSED["color"]) for t in self.conns])
        for name in listed or found:
            self.require(self.camera_topic("color", name), f"camera {name!r} colour image")
            self.require(self.camera_topic("depth", name), f"camera {name!r} depth image")
            info = self.topics.camera("camera_info", name)
            if info not in self.conns:
                raise GocError(
                    f"{self.path}: camera {name!r} has no intrinsics: CameraInfo topic {info} "
                    f"missing; the bag has: {self.listing()}"
                )
            for key in ("color", "depth"):
                self.check_type(self.camera_topic(key, name), COLOR_TYPES)
            self.check_type(self.topics.camera("segmentation", name), msg.IMAGE)
            self.check_type(info, msg.CAMERA_INFO)
        return listed or found

    def used_topics(self) -> list[str]:
        """Every topic of the bag that a replay decodes."""
        used = set(self.types())
        for name in self.cameras:
            used |= {self.camera_topic(k, name) for k in ("color", "depth")}
            used |= {self.topics.camera(k, name) for k in ("segmentation", "camera_info")}
        return sorted(used & set(self.conns))

    def _skip_unused(self) -> None:
        used = set(self.used_topics())
        skipped = [c for t, c in sorted(self.conns.items()) if t not in used]
        self.report["skipped_topics"] = [
            {"topic": c.topic, "type": c.msgtype, "messages": int(c.msgcount or 0)} for c in skipped
        ]
        if skipped:
            log.info(
                "%s: not read (not used by a replay): %s",
                self.path,
                ", ".join(f"{c.topic} [{c.msgtype}] x{int(c.msgcount or 0)}" for c in skipped),
            )

    # -- reading messages -----------------------------------------------------------------
    def first(self, topic: str) -> Any:
        """The first message on ``topic``, deserialised (``None`` when the topic is empty).

        Raises:
            GocError: The message does not decode, or the bag's index lists messages on
                ``topic`` that cannot be read (a corrupt bag).
        """
        conn = self.conns[topic]
        for _, _, raw in self._messages([conn]):
            return self.decode(conn, raw)
        self.check_count(conn, 0)
        return None

    def check_count(self, conn: Any, read: int) -> None:
        """Raise a GocError when fewer messages were read on ``conn`` than the bag lists."""
        listed = int(getattr(conn, "msgcount", 0) or 0)
        if read < listed:
            raise GocError(
                f"{self.path}: corrupt bag: {conn.topic} lists {listed} message(s), "
                f"{read} could be read"
            )

    def decode(self, conn: Any, raw: bytes) -> Any:
        """One message of the connection ``conn`` from its bytes.

        Raises:
            GocError: The bytes are not such a message (a corrupt bag).
        """
        try:
            return msg.deserialize(raw, conn.msgtype)
        except Exception as exc:  # rosbags' SerdeError and whatever corrupt bytes cause
            raise GocError(
                f"{self.path}: a message on {conn.topic} [{conn.msgtype}] does not decode: "
                f"corrupt bag ({exc})"
            ) from None

    def _messages(self, conns: list[Any]) -> Iterator[tuple[Any, int, bytes]]:
        try:
            yield from self.reader.messages(connections=conns)
        except GocError:
            raise
        except Exception as exc:
            raise GocError(f"{self.path}: corrupt or truncated bag ({exc})") from None

    def _meta(self) -> dict[str, Any]:
        if self.topics.scene not in self.conns:
            return {}
        first = self.first(self.topics.scene)
        try:
            meta = json.loads(first.data) if first is not None else {}
        except (json.JSONDecodeError, RecursionError, ValueError) as exc:
            raise GocError(
                f"{self.path}: scene metadata on {self.topics.scene} is not JSON ({exc})"
            ) from None
        meta = meta if isinstance(meta, dict) else {}
        problem = _meta_problem(meta)
        if problem:
            raise GocError(
                f"{self.path}: scene metadata on {self.topics.scene} is malformed: {problem}"
            )
        return meta

    def _known_objects(self, given: Mapping[str, Any] | None) -> dict[str, dict[str, Any]]:
        """``replay.objects`` updated by the metadata's ``objects`` (see :func:`_objects`)."""
        try:
            return _objects({**dict(given or {}), **self.meta.get("objects", {})})
        except (AttributeError, KeyError, TypeError, ValueError) as exc:
            raise GocError(
                f"{self.path}: objects (replay.objects or the scene metadata's) must map a "
                f"name to {{id: int, half: [x, y, z] or null}} ({type(exc).__name__}: {exc})"
            ) from None

    def _index(self) -> None:
        """The first pass (module docstring): small topics whole, image header stamps."""
        t = self.topics
        self.tf = TfBuffer(tolerance=self.tolerance)
        self.joints = JointSeries(tolerance=self.tolerance)
        self.keypoints: list[tuple[int, dict[str, np.ndarray]]] = []
        self.world_time: dict[int, float] = {}
        self.infos: dict[str, list[tuple[int, images.CameraModel]]] = {c: [] for c in self.cameras}
        self.stamps: dict[str, list[int]] = {}
        image_topics = {
            self.camera_topic(k, c): (k, c)
            for c in self.cameras
            for k in ("color", "depth", "segmentation")
        }
        image_topics = {k: v for k, v in image_topics.items() if k in self.conns}
        infos = {t.camera("camera_info", c): c for c in self.cameras}
        small = {t.joint_states, t.tf, t.tf_static, t.keypoints, t.world_time, *infos}
        conns = [c for top, c in self.conns.items() if top in small or top in image_topics]
        counts: Counter[str] = Counter()
        for conn, stamp, raw in self._messages(conns):
            counts[conn.topic] += 1
            if conn.topic in image_topics:
                self.stamps.setdefault(conn.topic, []).append(self._image_stamp(conn, raw))
                continue
            self._take(conn, stamp, self.decode(conn, raw), infos)
        for conn in conns:
            self.check_count(conn, counts[conn.topic])
        self.keypoints.sort(key=lambda r: r[0])

    def _image_stamp(self, conn: Any, raw: bytes) -> int:
        try:
            return header_stamp(raw)
        except ValueError as exc:
            raise GocError(f"{self.path}: a message on {conn.topic} is corrupt ({exc})") from None

    def _take(self, conn: Any, stamp: int, m: Any, infos: Mapping[str, str]) -> None:
        """File one decoded small-topic message; one it cannot take is a GocError."""
        t = self.topics
        try:
            if conn.topic in (t.tf, t.tf_static):
                for tf in m.transforms:
                    self.tf.add(tf, static=conn.topic == t.tf_static)
            elif conn.topic == t.joint_states:
                self._take_joints(stamp, m)
            elif conn.topic == t.keypoints:
                self.keypoints.append((_stamp_or(m.transforms, stamp), _points(m)))
            elif conn.topic == t.world_time:
                self.world_time[stamp] = float(m.data)
            else:
                self._take_info(infos[conn.topic], conn.topic, stamp, m)
        except GocError as exc:
            raise GocError(f"{self.path}: {conn.topic} at stamp {stamp}: {exc}") from None
        except (AttributeError, IndexError, KeyError, TypeError, ValueError) as exc:
            raise GocError(
                f"{self.path}: the message on {conn.topic} [{conn.msgtype}] at stamp {stamp} "
                f"is malformed ({type(exc).__name__}: {exc})"
            ) from None

    def _take_info(self, camera: str, topic: str, stamp: int, m: Any) -> None:
        k = np.asarray(m.k, float).reshape(-1)
        if k.size != 9 or not np.isfinite(k).all() or k[0] <= 0.0 or k[4] <= 0.0:
            raise GocError(
                f"{self.path}: camera {camera!r} has no intrinsics: K on {topic} is {k.tolist()}"
            )
        self.infos[camera].append((msg.stamp_ns(m) or stamp, images.camera_model(m)))

    def _take_joints(self, stamp: int, m: Any) -> None:
        names = list(m.name)
        if len(m.position) != len(names):
            raise ValueError(f"{len(names)} names but {len(m.position)} positions")
        vel = list(m.velocity) if len(m.velocity) == len(names) else [np.nan] * len(names)
        self.joints.add(msg.stamp_ns(m) or stamp, names, m.position, vel)

    # -- planning the steps ---------------------------------------------------------------
    def _plans(self) -> list[Plan]:
        """What each step reads (module docstring), before dropping steps without a state."""
        if not self.cameras:
            return [Plan(s, {}) for s in self._state_stamps()]
        sets = {c: self._camera_sets(c) for c in self.cameras}
        first = self.cameras[0]
        plans = []
        for stamp, parts in sets[first]:
            chosen = {first: parts}
            for other in self.cameras[1:]:
                k = latest_at([s for s, _ in sets[other]], stamp + self.slop_ns)
                if k is not None:
                    chosen[other] = sets[other][k][1]
            plans.append(Plan(stamp, chosen))
        return plans

    def _camera_sets(self, camera: str) -> list[tuple[int, dict[str, int]]]:
        """``(stamp, {key: log index})`` of the camera's paired frames, by stamp."""
        color = self.stamps.get(self.camera_topic("color", camera), [])
        depth = self.stamps.get(self.camera_topic("depth", camera), [])
        seg = self.stamps.get(self.topics.camera("segmentation", camera), [])
        pairing = pair_by_stamp(color, depth, self.slop_ns)
        self.report.setdefault("cameras", {})[camera] = {
            "color_frames": len(color),
            "depth_frames": len(depth),
            "pairs": len(pairing.pairs),
            "color_without_depth": len(pairing.lone_first),
            "depth_without_color": len(pairing.lone_second),
        }
        if pairing.lone_first or pairing.lone_second:
            log.warning(
                "%s: camera %r: %d colour frame(s) without a depth frame and %d depth frame(s) "
                "without a colour frame within %g s (by header stamp): dropped",
                self.path,
                camera,
                len(pairing.lone_first),
                len(pairing.lone_second),
                self.slop_ns * 1e-9,
            )
        sets = []
        for i, j in pairing.pairs:
            parts = {"color": i, "depth": j}
            k = nearest_within(seg, color[i], self.slop_ns)
            if k is not None:
                parts["segmentation"] = k
            sets.append((color[i], parts))
        return sorted(sets, key=lambda s: s[0])

    def _state_stamps(self) -> list[int]:
        """Step stamps of a bag without cameras: its joint states', else its tool frames'."""
        stamps = sorted({s for rows in self.joints.rows.values() for s, _, _ in rows})
        if not stamps:
            stamps = sorted({s for rows in self.tf.samples.values() for s, _ in rows})
        return stamps

    def _usable(self) -> None:
        """Drop the steps without a state; refuse a bag with none (naming why)."""
        kept: list[Plan] = []
        why: Counter[str] = Counter()
        for plan in self.plans:
            problem = self.arms.problem(plan.stamp) or self._pose_problem(plan)
            if problem is None:
                kept.append(plan)
            else:
                why[problem] += 1
        self.report["steps"] = len(kept)
        self.report["dropped_steps"] = sum(why.values())
        if why:
            log.warning(
                "%s: %d of %d step(s) dropped: %s",
                self.path,
                sum(why.values()),
                len(self.plans),
                "; ".join(f"{n} x {p}" for p, n in why.most_common(3)),
            )
        if not kept:
            raise GocError(f"{self.path}: no usable step: {self._no_steps(why)}")
        self.plans = kept
        self.t0 = kept[0].stamp

    def _no_steps(self, why: Counter[str]) -> str:
        if why:
            return f"every step lacks something: {why.most_common(1)[0][0]}"
        if self.cameras:
            cams = self.report.get("cameras", {})
            return "no camera frame pairs a colour and a depth image by header stamp: " + "; ".join(
                f"{c}: {r['color_frames']} colour, {r['depth_frames']} depth, 0 pairs within "
                f"{self.slop_ns * 1e-9:g} s (replay.slop)"
                for c, r in cams.items()
            )
        return f"no message on {self.topics.joint_states} or {self.topics.tf}"

    def _pose_problem(self, plan: Plan) -> str | None:
        for name in plan.images:
            try:
                self._extrinsic(name, plan.stamp)
            except GocError as exc:
                if "has no pose" in str(exc) and not self.tf.parents:
                    raise GocError(f"{self.path}: {exc}") from None
                return str(exc)
        return None

    def _intrinsic(self, camera: str) -> tuple[np.ndarray, str]:
        rows = self.infos.get(camera, [])
        topic = self.topics.camera("camera_info", camera)
        if not rows:
            raise GocError(
                f"{self.path}: camera {camera!r} has no intrinsics: no message on {topic}"
            )
        model = rows[0][1]
        if not np.isfinite(model.k).all() or model.k[0, 0] <= 0.0 or model.k[1, 1] <= 0.0:
            raise GocError(
                f"{self.path}: camera {camera!r} has no intrinsics: K on {topic} is "
                f"{model.k.reshape(-1).tolist()}"
            )
        return model.k, model.frame_id

    def model(self, camera: str, stamp: int) -> images.CameraModel:
        """The camera model of ``camera`` in force at ``stamp`` [ns] (else its first)."""
        rows = self.infos[camera]
        k = latest_at([s for s, _ in rows], stamp)
        return rows[0 if k is None else k][1]

    def _extrinsic(self, camera: str, stamp: int) -> np.ndarray:
        """World -> camera ``[R | t]`` at ``stamp``: the metadata's, else from tf."""
        exact = self.meta.get("cameras", {}).get(camera, {}).get("extrinsic")
        if exact is not None:
            return np.asarray(exact, float)
        frame = self.model(camera, stamp).frame_id
        return camera_extrinsic(self.tf, self.topics.world_frame, frame, camera, stamp)

    def _warn_optional(self) -> None:
        for name in self.cameras:
            topic = self.topics.camera("segmentation", name)
            if topic not in self.conns:
                log.warning("%s: camera %r has no segmentation (%s)", self.path, name, topic)
        if self.topics.keypoints not in self.conns:
            log.warning(
                "%s: no true keypoints (%s): no perception error", self.path, self.topics.keypoints
            )
        if not self.meta:
            log.warning("%s: no scene metadata (%s)", self.path, self.topics.scene)
        if not self.objects:
            log.warning("%s: objects' segmentation ids unknown (give replay.objects)", self.path)

    # -- the steps ------------------------------------------------------------------------
    def steps(self) -> Iterator[Step]:
        """The recorded observations, in stamp order (see the module docstring)."""
        self._prev: tuple[float, np.ndarray] | None = None
        if not self.cameras:
            for plan in self.plans:
                yield self._step(plan, {})
            self.arms.warn_if_still()
            return
        wanted: Counter[tuple[str, int]] = Counter()
        for plan in self.plans:
            for cam, parts in plan.images.items():
                for key, k in parts.items():
                    wanted[(self._topic_of(key, cam), k)] += 1
        topics = {t for t, _ in wanted}
        held: dict[tuple[str, int], Any] = {}
        seen: Counter[str] = Counter()
        pending = iter(self.plans)
        current = next(pending, None)
        conns = [self.conns[t] for t in sorted(topics)]
        for conn, _, raw in self._messages(conns):
            slot = (conn.topic, seen[conn.topic])
            seen[conn.topic] += 1
            if slot in wanted:
                held[slot] = (conn, raw)
            while current is not None and self._ready(current, held):
                yield self._step(current, held)
                self._release(current, held, wanted)
                current = next(pending, None)
        for conn in conns:
            self.check_count(conn, seen[conn.topic])
        self.arms.warn_if_still()

    def _topic_of(self, key: str, camera: str) -> str:
        return (
            self.camera_topic(key, camera)
            if key != "segmentation"
            else self.topics.camera(key, camera)
        )

    def _ready(self, plan: Plan, held: Mapping[tuple[str, int], Any]) -> bool:
        return all(
            (self._topic_of(key, cam), k) in held
            for cam, parts in plan.images.items()
            for key, k in parts.items()
        )

    def _release(self, plan: Plan, held: dict[tuple[str, int], Any], wanted: Counter[Any]) -> None:
        for cam, parts in plan.images.items():
            for key, k in parts.items():
                ref = (self._topic_of(key, cam), k)
                wanted[ref] -= 1
                if wanted[ref] <= 0:
                    held.pop(ref, None)

    def _step(self, plan: Plan, held: Mapping[tuple[str, int], Any]) -> Step:
        """The observation of ``plan``; what keeps it from being built names the bag."""
        try:
            q, qd, closed, rot = self.arms.state(plan.stamp)
            frames = self._frames(plan, held) if self.cameras else {}
        except GocError as exc:
            if str(self.path) in str(exc):
                raise
            raise GocError(f"{self.path}: at stamp {plan.stamp}: {exc}") from None
        except (IndexError, KeyError, TypeError, ValueError) as exc:
            raise GocError(
                f"{self.path}: the observation at stamp {plan.stamp} cannot be built from the "
                f"recorded messages ({type(exc).__name__}: {exc})"
            ) from None
        exact = self.world_time.get(plan.stamp)
        t = exact if exact is not None else (plan.stamp - self.t0) * 1e-9
        qd, self._prev = differenced(qd, q, t, self._prev), (t, q)
        k = latest_at([s for s, _ in self.keypoints], plan.stamp)
        kps = dict(self.keypoints[k][1]) if k is not None else {}
        return Step(plan.stamp, t, q, qd, closed, frames, kps, rot if self.tool_rotations else None)

    def _frames(self, plan: Plan, held: Mapping[tuple[str, int], Any]) -> dict[str, Any]:
        cams = {}
        for name, parts in plan.images.items():
            decoded = {
                key: self.decode(*held[(self._topic_of(key, name), k)]) for key, k in parts.items()
            }
            model = self.model(name, plan.stamp)
            try:
                rgb, depth = images.aligned(model, decoded["color"], decoded["depth"])
            except GocError as exc:
                raise GocError(f"camera {name!r}: {exc}") from None
            if not (depth > 0.0).any():
                self._no_depth(name, plan.stamp)
            cam = {
                "rgb": rgb,
                "depth": depth,
                "intrinsic": model.k,
                "extrinsic": self._extrinsic(name, plan.stamp),
            }
            if "segmentation" in decoded:
                cam["segmentation"] = msg.image_array(decoded["segmentation"]).astype(int)
            cams[name] = cam
        return {"cameras": cams, "objects": self.objects}

    def _no_depth(self, camera: str, stamp: int) -> None:
        """Count a depth frame without one valid pixel; warn at the camera's first."""
        counts = self.report.setdefault("depth_frames_without_a_return", {})
        counts[camera] = counts.get(camera, 0) + 1
        if counts[camera] == 1:
            log.warning(
                "%s: camera %r: the depth frame at stamp %d has no valid pixel (every one NaN, "
                "inf, 0 or negative): nothing in it can be seen (more are counted in the "
                "metrics' bag_report)",
                self.path,
                camera,
                stamp,
            )

    def decisions(self) -> list[dict[str, Any]]:
        """The recorded run's decisions (rows of :func:`goc_bag.decisions.decisions`).

        Raises:
            GocError: A corrupt message, or one that is not JSON.
        """
        if self.topics.decisions not in self.conns:
            return []
        conn = self.conns[self.topics.decisions]
        rows = []
        for _, _, raw in self._messages([conn]):
            try:
                rows.append(json.loads(self.decode(conn, raw).data))
            except (json.JSONDecodeError, RecursionError, ValueError) as exc:
                raise GocError(
                    f"{self.path}: a decision on {conn.topic} is not JSON ({exc})"
                ) from None
        return rows

    def close(self) -> None:
        """Close the file (never raises: a corrupt bag may fail to close cleanly)."""
        with contextlib.suppress(Exception):
            self.reader.close()


def _stamp_or(transforms: Sequence[Any], stamp: int) -> int:
    """The first transform's header stamp, else the log stamp ``stamp`` [ns]."""
    return (msg.stamp_ns(transforms[0]) or stamp) if len(transforms) else stamp


def _points(m: Any) -> dict[str, np.ndarray]:
    """Keypoint name -> position [m] of a ``TFMessage`` of true keypoints."""
    return {
        str(tf.child_frame_id): np.array(
            [tf.transform.translation.x, tf.transform.translation.y, tf.transform.translation.z]
        )
        for tf in m.transforms
    }


def _meta_problem(meta: dict[str, Any]) -> str | None:
    """What keeps the scene metadata from being read (``None``: nothing).

    Its ``task`` must be a string, ``agents`` a list of strings, ``cameras``, ``objects``
    and ``margins`` mappings (each camera's ``extrinsic`` a 3 x 4 matrix of numbers),
    ``margins`` and ``goal_slack`` numbers; other entries are not read.
    """
    if "task" in meta and not isinstance(meta["task"], str):
        return f"task is {type(meta['task']).__name__}, not a string"
    agents = meta.get("agents", [])
    if not isinstance(agents, list) or not all(isinstance(a, str) for a in agents):
        return "agents is not a list of names"
    for key in ("cameras", "objects", "margins"):
        if not isinstance(meta.get(key, {}), dict):
            return f"{key} is {type(meta[key]).__name__}, not a mapping"
    for name, cam in meta.get("cameras", {}).items():
        extrinsic = cam.get("extrinsic") if isinstance(cam, dict) else None
        if not isinstance(cam, dict) or not (extrinsic is None or _matrix(extrinsic, (3, 4))):
            return f"camera {name!r}: expected {{extrinsic: 3 x 4 matrix or null}}"
    numbers = [*meta.get("margins", {}).values(), meta.get("goal_slack", 0.0)]
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in numbers):
        return "margins and goal_slack must be numbers"
    return None


def _matrix(value: Any, shape: tuple[int, int]) -> bool:
    """Whether ``value`` is a finite matrix of numbers of ``shape``."""
    try:
        array = np.asarray(value, float)
    except (TypeError, ValueError):
        return False
    return array.shape == shape and bool(np.isfinite(array).all())


def _objects(data: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """The frames' ``objects`` entry: name -> ``{id: int, half: (3,) array or None}``."""
    return {
        str(n): {
            "id": int(o["id"]),
            "half": None if o.get("half") is None else np.asarray(o["half"], float),
        }
        for n, o in data.items()
    }

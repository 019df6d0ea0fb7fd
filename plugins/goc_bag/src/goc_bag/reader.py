"""Reading a ROS 2 bag (an ``.mcap`` file or a rosbag2 directory) as a sequence of steps.

One step per message of the reference topic: the first camera's colour image, or
``joint_states`` in a bag without cameras. A step holds the latest message of every other
topic stamped at or before it (messages are read in stamp order, one at a time): the
agents' configurations ``q`` (from ``{agent}/x, /y, /z, /theta`` joints, else from the
tool frames on ``tf``: ``theta = atan2(R_21, R_11)``), velocities ``qd`` (the joints'
velocities, else finite differences), grippers (joint ``{agent}/gripper`` > 0.5), the
camera frames in the frames format of :mod:`goc_framework.perception.rgbd` and the true keypoints.

Required: ``joint_states`` or ``tf``; for every camera its colour, depth and
``CameraInfo`` topics with a non-zero ``K``, and its pose (the scene metadata's exact
extrinsic, else ``tf_static`` from ``world_frame`` to the ``CameraInfo`` frame id).
Optional, with a logged warning when missing: segmentation, true keypoints, the scene
metadata, the exact world time (else ``stamp * 1e-9``).

A bag that cannot be used is a :class:`~goc_framework.errors.GocError` naming the bag and
what is wrong, whenever it shows: when it is opened (not MCAP, truncated, a topic of
another message type than :meth:`Bag.types` says, malformed scene metadata) or while its
messages are read (a corrupt chunk, a message that does not decode).

It is one module of over 500 lines because opening a bag, checking it and reading its
messages share one file handle and one notion of a corrupt bag.
"""

from __future__ import annotations

import contextlib
import json
import logging
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import Reader

from goc_bag import messages as msg
from goc_bag.topics import Topics
from goc_framework.errors import GocError, choices

log = logging.getLogger(__name__)

AXES = ("x", "y", "z", "theta")


@dataclass
class Step:
    """One recorded observation.

    Attributes:
        stamp: Stamp [ns].
        t: World time [s].
        q: ``(M, 4)`` configurations.
        qd: ``(M, 4)`` velocities.
        closed: ``(M,)`` gripper states.
        frames: Camera frames (empty without cameras).
        keypoints: True keypoints [m] (empty without them).
        rotations: ``(M, 3, 3)`` the tool frames' orientations on ``tf`` (``None``: not read,
            see :attr:`Bag.tool_rotations`).
    """

    stamp: int
    t: float
    q: np.ndarray
    qd: np.ndarray
    closed: np.ndarray
    frames: dict[str, Any] = field(default_factory=dict)
    keypoints: dict[str, np.ndarray] = field(default_factory=dict)
    rotations: np.ndarray | None = None


def _open(path: Path) -> Reader:
    """An open rosbags reader, or a GocError naming what is wrong with the file."""
    if not path.exists():
        raise GocError(f"replay.path={path}: no such file or directory")
    if path.is_file() and path.suffix != ".mcap":
        raise GocError(f"replay.path={path}: not an .mcap file or a rosbag2 directory")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # rosbags raises several types for corrupt files
        raise GocError(f"replay.path={path}: not a readable ROS 2 bag ({exc})") from None
    return reader


class Bag:
    """A recorded bag opened for replay (see the module docstring).

    Args:
        path: ``.mcap`` file or rosbag2 directory.
        topics: Topic names.
        agents: Agent names, in the planner's order.
        objects: Object name -> ``{id, half}`` where the scene metadata has none.
        tool_rotations: Whether the tool frames on ``tf`` carry the tools' true orientations
            (each step's ``rotations``). ``None``: what the scene metadata says (no: a bag
            without it; a real robot's ``tf`` does carry them: say so).

    Raises:
        GocError: Missing or unreadable file, a required topic missing (the message lists
            the bag's topics), a camera without intrinsics or pose.
    """

    def __init__(
        self,
        path: Path,
        topics: Topics,
        agents: Sequence[str],
        objects: Mapping[str, Any] | None = None,
        tool_rotations: bool | None = None,
    ) -> None:
        self.path, self.topics = Path(path), topics
        self.agents = list(agents)
        self.given_rotations = tool_rotations
        self.reader = _open(self.path)
        try:
            self._load(objects)
        except BaseException:
            self.close()
            raise

    def _load(self, objects: Mapping[str, Any] | None) -> None:
        """Read the bag's connections, metadata and cameras (see the class docstring)."""
        topics = self.topics
        self.conns = {c.topic: c for c in self.reader.connections}
        for topic, msgtype in self.types().items():
            self.check_type(topic, msgtype)
        self.meta = self._meta()
        self.objects = self._known_objects(objects)
        given = self.given_rotations
        self.tool_rotations = bool(
            self.meta.get("tool_rotations", False) if given is None else given
        )
        if topics.joint_states not in self.conns:
            self.require(topics.tf, f"{topics.joint_states} or tf (agent tool frames)")
        self.cameras = self._cameras()
        self.intrinsics = {c: self._intrinsic(c) for c in self.cameras}
        self.extrinsics = self._extrinsics()
        self._warn_optional()

    def types(self) -> dict[str, str]:
        """The message type of every topic this reader knows apart from the cameras'."""
        t = self.topics
        fixed = {t.joint_states: msg.JOINT_STATE, t.tf: msg.TF, t.tf_static: msg.TF}
        fixed |= {t.keypoints: msg.TF, t.scene: msg.STRING, t.decisions: msg.STRING}
        return fixed | {t.world_time: msg.FLOAT64}

    def check_type(self, topic: str, msgtype: str) -> None:
        """Raise a GocError when the bag has ``topic`` with another message type."""
        conn = self.conns.get(topic)
        if conn is not None and conn.msgtype != msgtype:
            raise GocError(
                f"{self.path}: topic {topic} holds {conn.msgtype} messages, not {msgtype}; "
                f"the bag has: {self.listing()}"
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
        except (json.JSONDecodeError, RecursionError) as exc:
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

    def _cameras(self) -> list[str]:
        listed = sorted(self.meta.get("cameras", {}))
        found = self.topics.cameras_in(list(self.conns))
        for name in listed or found:
            self.require(self.topics.camera("color", name), f"camera {name!r} colour image")
            self.require(self.topics.camera("depth", name), f"camera {name!r} depth image")
            info = self.topics.camera("camera_info", name)
            if info not in self.conns:
                raise GocError(
                    f"{self.path}: camera {name!r} has no intrinsics: CameraInfo topic {info} "
                    f"missing; the bag has: {self.listing()}"
                )
            for key in ("color", "depth", "segmentation"):
                self.check_type(self.topics.camera(key, name), msg.IMAGE)
            self.check_type(info, msg.CAMERA_INFO)
        return listed or found

    def _intrinsic(self, camera: str) -> tuple[np.ndarray, str]:
        info = self.first(self.topics.camera("camera_info", camera))
        k = np.zeros((3, 3)) if info is None else np.asarray(info.k, float).reshape(3, 3)
        if not np.any(k) or k[0, 0] == 0.0 or k[1, 1] == 0.0:
            raise GocError(
                f"{self.path}: camera {camera!r} has no intrinsics: K on "
                f"{self.topics.camera('camera_info', camera)} is {k.reshape(-1).tolist()}"
            )
        return k, "" if info is None else str(info.header.frame_id)

    def _extrinsics(self) -> dict[str, np.ndarray]:
        out, static = {}, None
        for name in self.cameras:
            exact = self.meta.get("cameras", {}).get(name, {}).get("extrinsic")
            if exact is not None:
                out[name] = np.asarray(exact, float)
                continue
            static = self._static_tree() if static is None else static
            try:
                out[name] = _world_to_camera(
                    static, self.topics.world_frame, self.intrinsics[name][1], name
                )
            except GocError as exc:
                raise GocError(f"{self.path}: {exc}") from None
        return out

    def _static_tree(self) -> dict[str, tuple[str, np.ndarray]]:
        """Child frame -> (parent frame, pose of the child in the parent) of ``tf_static``."""
        tree: dict[str, tuple[str, np.ndarray]] = {}
        if self.topics.tf_static not in self.conns:
            return tree
        conn = self.conns[self.topics.tf_static]
        read = 0
        for _, _, raw in self._messages([conn]):
            read += 1
            for tf in self.decode(conn, raw).transforms:
                tree[str(tf.child_frame_id)] = (str(tf.header.frame_id), msg.pose(tf))
        self.check_count(conn, read)
        return tree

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
        if self.topics.joint_states not in self.conns:
            log.warning(
                "%s: no %s: configurations from tool frames", self.path, self.topics.joint_states
            )

    def steps(self) -> Iterator[Step]:
        """The recorded observations, in stamp order (see the module docstring)."""
        ref = (
            self.topics.camera("color", self.cameras[0])
            if self.cameras
            else self.topics.joint_states
        )
        if ref not in self.conns:
            ref = self.topics.tf
        state = _State(self)
        pending: int | None = None
        for conn, stamp, raw in self._messages(list(self.conns.values())):
            if pending is not None and stamp > pending:
                step = self._step(state, pending)
                yield step
                pending = None
            self._apply(state, conn, stamp, raw)
            if conn.topic == ref:
                pending = stamp
        if pending is not None:
            step = self._step(state, pending)
            yield step

    def _apply(self, state: _State, conn: Any, stamp: int, raw: bytes) -> None:
        """Hand one message to ``state``; a message it cannot take is a GocError."""
        m = self.decode(conn, raw)
        try:
            state.apply(conn.topic, stamp, m)
        except (AttributeError, IndexError, KeyError, TypeError, ValueError) as exc:
            raise GocError(
                f"{self.path}: the message on {conn.topic} [{conn.msgtype}] at stamp {stamp} "
                f"is malformed ({type(exc).__name__}: {exc})"
            ) from None

    def _step(self, state: _State, stamp: int) -> Step:
        """The observation at ``stamp``; what keeps it from being built names the bag."""
        try:
            return state.step(stamp)
        except GocError as exc:
            if str(self.path) in str(exc):
                raise
            raise GocError(f"{self.path}: at stamp {stamp}: {exc}") from None
        except (IndexError, KeyError, TypeError, ValueError) as exc:
            raise GocError(
                f"{self.path}: the observation at stamp {stamp} cannot be built from the "
                f"recorded messages ({type(exc).__name__}: {exc})"
            ) from None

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
            except (json.JSONDecodeError, RecursionError) as exc:
                raise GocError(
                    f"{self.path}: a decision on {conn.topic} is not JSON ({exc})"
                ) from None
        return rows

    def close(self) -> None:
        """Close the file (never raises: a corrupt bag may fail to close cleanly)."""
        with contextlib.suppress(Exception):
            self.reader.close()


def _world_to_camera(
    tree: dict[str, tuple[str, np.ndarray]], world: str, frame: str, camera: str
) -> np.ndarray:
    """The extrinsic ``[R | t]`` (world -> camera) from the chain of static transforms."""
    pose, node = np.hstack([np.eye(3), np.zeros((3, 1))]), frame
    for _ in range(len(tree) + 1):
        if node == world:
            r, t = pose[:, :3], pose[:, 3]
            return np.hstack([r.T, (-r.T @ t)[:, None]])
        if node not in tree:
            break
        parent, rel = tree[node]
        pose = np.hstack([rel[:, :3] @ pose[:, :3], (rel[:, :3] @ pose[:, 3] + rel[:, 3])[:, None]])
        node = parent
    raise GocError(
        f"camera {camera!r} has no pose: no chain of tf_static transforms from {world!r} to "
        f"its frame {frame!r}; frames there: {choices(tree) if tree else 'none'}"
    )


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


class _State:
    """The latest message of every topic, turned into a :class:`Step` on demand."""

    def __init__(self, bag: Bag) -> None:
        self.bag, self.topics = bag, bag.topics
        self.joints: dict[str, tuple[float, float]] = {}
        self.tools: dict[str, np.ndarray] = {}
        self.images: dict[str, Any] = {}
        self.keypoints: dict[str, np.ndarray] = {}
        self.time: tuple[int, float] | None = None
        self.prev: tuple[float, np.ndarray] | None = None
        self.kinds = self._kinds()

    def _kinds(self) -> dict[str, tuple[str, str]]:
        """Topic -> (kind, camera) for every topic a step reads."""
        kinds = {self.topics.joint_states: ("joints", ""), self.topics.tf: ("tf", "")}
        kinds |= {self.topics.keypoints: ("keypoints", ""), self.topics.world_time: ("time", "")}
        for name in self.bag.cameras:
            for key in ("color", "depth", "segmentation"):
                kinds[self.topics.camera(key, name)] = (key, name)
        return kinds

    def apply(self, topic: str, stamp: int, m: Any) -> None:
        """Take one message."""
        kind, camera = self.kinds.get(topic, ("", ""))
        if kind == "joints":
            vel = list(m.velocity) if len(m.velocity) == len(m.name) else [np.nan] * len(m.name)
            self.joints.update(zip(m.name, zip(m.position, vel, strict=True), strict=True))
        elif kind == "tf":
            self.tools.update({str(tf.child_frame_id): msg.pose(tf) for tf in m.transforms})
        elif kind == "keypoints":
            self.keypoints = {
                str(tf.child_frame_id): np.array(
                    [
                        tf.transform.translation.x,
                        tf.transform.translation.y,
                        tf.transform.translation.z,
                    ]
                )
                for tf in m.transforms
            }
        elif kind == "time":
            self.time = (stamp, float(m.data))
        elif kind:
            self.images[f"{camera}/{kind}"] = m

    def step(self, stamp: int) -> Step:
        """The observation at ``stamp`` [ns]."""
        t = self.time[1] if self.time is not None and self.time[0] == stamp else stamp * 1e-9
        q, qd, closed = self._configurations(t)
        frames = self._frames() if self.bag.cameras else {}
        return Step(stamp, t, q, qd, closed, frames, dict(self.keypoints), self._rotations())

    def _rotations(self) -> np.ndarray | None:
        """The tools' orientations, when the bag's tool frames carry them (every agent's)."""
        frames = [self.topics.tool(a) for a in self.bag.agents]
        if not self.bag.tool_rotations or not all(f in self.tools for f in frames):
            return None
        return np.stack([self.tools[f][:, :3] for f in frames])

    def _configurations(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        agents = self.bag.agents
        names = [f"{a}/{axis}" for a in agents for axis in AXES]
        if all(n in self.joints for n in names):
            pv = np.array([self.joints[n] for n in names], float)
            q, qd = pv[:, 0].reshape(-1, 4), pv[:, 1].reshape(-1, 4)
        else:
            q = np.array([self._tool(a) for a in agents])
            qd = np.full_like(q, np.nan)
        if np.isnan(qd).any():
            dq = (
                (q - self.prev[1]) / (t - self.prev[0]) if self.prev and t > self.prev[0] else 0 * q
            )
            qd = np.where(np.isnan(qd), dq, qd)
        self.prev = (t, q)
        closed = np.array([self.joints.get(f"{a}/gripper", (0.0, 0.0))[0] > 0.5 for a in agents])
        return q, qd, closed

    def _tool(self, agent: str) -> np.ndarray:
        frame = self.topics.tool(agent)
        if frame not in self.tools:
            raise GocError(
                f"{self.bag.path}: agent {agent!r} has neither joints {agent}/x.. on "
                f"{self.topics.joint_states} nor a tool frame {frame!r} on {self.topics.tf}; "
                f"joints: {choices(self.joints) if self.joints else 'none'}"
            )
        pose = self.tools[frame]
        return np.array([*pose[:, 3], np.arctan2(pose[2, 1], pose[1, 1])])

    def _frames(self) -> dict[str, Any]:
        cams = {}
        for name in self.bag.cameras:
            color, depth = self.images.get(f"{name}/color"), self.images.get(f"{name}/depth")
            if color is None or depth is None:
                continue
            cam = {
                "rgb": msg.rgb(color),
                "depth": msg.depth(depth),
                "intrinsic": self.bag.intrinsics[name][0],
                "extrinsic": self.bag.extrinsics[name],
            }
            seg = self.images.get(f"{name}/segmentation")
            if seg is not None:
                cam["segmentation"] = msg.image_array(seg).astype(int)
            cams[name] = cam
        return {"cameras": cams, "objects": self.bag.objects}

"""An arm's state as real robots publish it: joint states, a URDF and the tool on ``tf``.

The planner sees agent ``i`` as ``q = (x, y, z, theta)``: the tool centre point (TCP) in the
world frame [m] and one tool angle ``theta`` [rad]. A real arm publishes its joints
(``sensor_msgs/JointState``) and a URDF; the TCP pose ``[R | t]`` is forward kinematics
along the URDF's chain from its base link to the tool link, placed in the world by the
base's pose, and ``theta`` is read from ``R`` by a tool convention (:data:`CONVENTIONS`):

- ``goc`` (the project's own, see :func:`goc_bag.writer.tool_pose`): the tool is turned by
  ``theta`` about the world ``x`` axis, ``R = R_x(theta)``; ``theta = atan2(R_21, R_11)``.
- ``approach`` (real arms, ManiSkill's top-down grasp): the tool ``z`` axis is the approach
  direction, straight down at ``theta = 0``, and ``theta`` turns the tool about its own
  ``y`` axis (the line through the fingers): ``R = R_z(yaw) D R_y(theta)`` with
  ``D = diag(1, -1, -1)``. The tool ``y`` axis gives the yaw, ``yaw = atan2(R_01, -R_11)``;
  in that frame the tool ``z`` axis ``z' = R_z(yaw)^T R e_z = (sin theta, ., -cos theta)``,
  so ``theta = atan2(z'_x, -z'_z)`` whatever the yaw.

One agent's mapping from the bag to its URDF is an :class:`ArmSpec` (parsed from the
configuration by :meth:`ArmSpec.from_config`); an :class:`ArmModel` does the kinematics.
:func:`chain_transforms` gives the link-to-parent transforms robot_state_publisher would put
on ``/tf``, and :func:`ik` a numerical inverse kinematics for recorders and tests.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
import io
import os
import stat
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from goc_framework.errors import ConfigError, GocError, choices

CONVENTIONS = ("goc", "approach")
"""Tool conventions: how ``theta`` [rad] is read from a tool orientation ``R``."""
SOURCES = ("tf", "joints")
"""Where an arm's tool pose comes from: a ``tf`` frame, or joint states through a URDF."""
KEYS = (
    "source",
    "urdf",
    "prefix",
    "joints",
    "base_frame",
    "tool_link",
    "tool_frame",
    "gripper_joints",
    "closed_below",
    "convention",
)
"""The keys of one arm's configuration (see :meth:`ArmSpec.from_config`)."""

PANDA = "panda"
"""``urdf: panda``: the Panda URDF ManiSkill ships (:func:`panda_urdf`)."""
PANDA_TOOL_LINK = "panda_hand_tcp"
PANDA_FINGERS = ("panda_finger_joint1",)
"""The Panda's actuated finger joint (``panda_finger_joint2`` mimics it)."""
PANDA_CLOSED_BELOW = 0.039
"""A Panda finger joint runs from 0 (shut) to 0.04 (open) [m]: below this it is closing."""
MAX_URDF_BYTES = 16 * 2**20
"""Largest URDF file read [bytes]."""
MOVING = ("revolute", "continuous", "prismatic")
"""Joint types along a chain besides ``fixed`` (floating and planar joints are refused)."""
DOWN = np.diag([1.0, -1.0, -1.0])
"""Tool orientation of the ``approach`` convention at ``theta = 0``, ``yaw = 0``."""
ORIENTATION_SCALE = 0.1
"""Weight of the orientation residual ``R - R*`` against the position residual in :func:`ik` [m]."""
IK_POSITION_TOL = 1e-4
"""Largest TCP position error :func:`ik` accepts [m]."""
IK_ANGLE_TOL = 1e-3
"""Largest TCP orientation error :func:`ik` accepts [rad]."""


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def check_convention(convention: str) -> str:
    """``convention`` if it is one of :data:`CONVENTIONS`.

    Raises:
        ConfigError: Another name (the message lists the valid ones).
    """
    if convention not in CONVENTIONS:
        raise ConfigError(f"unknown tool convention {convention!r}; valid: {choices(CONVENTIONS)}")
    return convention


def rotation_of(theta: float, convention: str, yaw: float = 0.0) -> np.ndarray:
    """The tool orientation ``R`` at tool angle ``theta`` [rad] (see the module docstring).

    Args:
        theta: Tool angle [rad].
        convention: One of :data:`CONVENTIONS`.
        yaw: Rotation about the world ``z`` axis [rad] (``approach``; ``goc`` has no yaw
            and ignores it).

    Returns:
        ``(3, 3)``: ``R_x(theta)`` (``goc``) or ``R_z(yaw) D R_y(theta)`` (``approach``).

    Raises:
        ConfigError: An unknown convention.
    """
    if check_convention(convention) == "goc":
        return _rot_x(theta)
    return _rot_z(yaw) @ DOWN @ _rot_y(theta)


def theta_of(rotation: np.ndarray, convention: str) -> float:
    """The tool angle ``theta`` [rad] of a tool orientation (see the module docstring).

    Args:
        rotation: ``(3, 3)`` tool orientation ``R`` in the world frame.
        convention: One of :data:`CONVENTIONS`.

    Returns:
        ``theta`` in ``[-pi, pi]``: ``atan2(R_21, R_11)`` (``goc``), or
        ``atan2(cos(yaw) R_02 + sin(yaw) R_12, -R_22)`` with ``yaw = atan2(R_01, -R_11)``
        (``approach``; the yaw, and so ``theta``, is undefined where the tool ``y`` axis
        is vertical).

    Raises:
        ConfigError: An unknown convention.
    """
    r = np.asarray(rotation, float)
    if check_convention(convention) == "goc":
        return float(np.arctan2(r[2, 1], r[1, 1]))
    yaw = np.arctan2(r[0, 1], -r[1, 1])
    along = np.cos(yaw) * r[0, 2] + np.sin(yaw) * r[1, 2]
    return float(np.arctan2(along, -r[2, 2]))


def tool_state(pose: np.ndarray, convention: str) -> tuple[np.ndarray, np.ndarray]:
    """``q = (x, y, z, theta)`` and ``R`` of a tool pose ``[R | t]`` in the world frame.

    Args:
        pose: ``(3, 4)`` or ``(4, 4)`` tool pose (``t`` [m]).
        convention: One of :data:`CONVENTIONS`.

    Returns:
        ``q`` ``(4,)`` (``t`` [m], ``theta`` [rad] by :func:`theta_of`) and ``R`` ``(3, 3)``.

    Raises:
        ConfigError: An unknown convention.
    """
    pose = np.asarray(pose, float)
    rotation = pose[:3, :3].copy()
    return np.append(pose[:3, 3], theta_of(rotation, convention)), rotation


def panda_urdf() -> Path:
    """The Panda URDF shipped by ManiSkill (found without importing it).

    Raises:
        ConfigError: ManiSkill is not installed.
    """
    spec = importlib.util.find_spec("mani_skill")
    if spec is None or not spec.submodule_search_locations:
        raise ConfigError("urdf: panda needs ManiSkill (mani_skill) installed")
    root = Path(next(iter(spec.submodule_search_locations)))
    return root / "assets" / "robots" / "panda" / "panda_v2.urdf"


@dataclass(frozen=True, eq=False)
class Joint:
    """One URDF joint, as forward kinematics uses it.

    Attributes:
        name: URDF joint name.
        kind: URDF type (``fixed``, ``revolute``, ``continuous``, ``prismatic``, ...).
        parent: Parent link.
        child: Child link.
        origin: ``(4, 4)`` child-at-zero in the parent frame.
        axis: ``(3,)`` unit axis in the joint frame.
        lower: Lower limit [rad or m] (``-inf``: none).
        upper: Upper limit [rad or m] (``inf``: none).
        mimic: ``(joint, multiplier, offset)``: this joint's value is
            ``multiplier * value(joint) + offset``; ``None``: actuated on its own.
    """

    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float = -np.inf
    upper: float = np.inf
    mimic: tuple[str, float, float] | None = None

    def motion(self, value: float) -> np.ndarray:
        """``(4, 4)`` child in the parent frame at joint ``value`` [rad or m].

        ``origin @ [Rot(axis, value) | 0]`` (revolute, continuous),
        ``origin @ [I | axis value]`` (prismatic), ``origin`` (fixed).
        """
        if self.kind == "fixed":
            return self.origin
        local = np.eye(4)
        if self.kind == "prismatic":
            local[:3, 3] = self.axis * value
        else:
            local[:3, :3] = _axis_rotation(self.axis, value)
        return self.origin @ local


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: ``I + sin(a) K + (1 - cos(a)) K^2`` with ``K = [axis]_x``."""
    k = _skew(axis)
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@dataclass(frozen=True, eq=False)
class Urdf:
    """The joints of a parsed URDF file (see :func:`load_urdf`).

    Attributes:
        path: The file.
        joints: Joint name -> joint.
        links: Link names.
    """

    path: Path
    joints: Mapping[str, Joint]
    links: frozenset[str]
    model: Any = None

    def forward(self, values: Mapping[str, float], tool_link: str, base_link: str) -> np.ndarray:
        """``(4, 4)`` ``tool_link`` in ``base_link`` at the URDF joints' ``values``.

        yourdfpy's forward kinematics (its scene graph, mimic joints included).
        """
        self.model.update_cfg(dict(values))
        return np.asarray(self.model.get_transform(tool_link, base_link), float)

    def chain(self, tool_link: str) -> tuple[str, tuple[Joint, ...]]:
        """The root link and the joints from it to ``tool_link``, root first.

        Raises:
            ConfigError: ``tool_link`` is not a link of the file (the message lists them), a
                link is the child of two joints or of a loop, or a joint along the chain
                is floating or planar or mimics a joint that is not actuated on its own.
        """
        if tool_link not in self.links:
            raise ConfigError(
                f"URDF {self.path} has no link {tool_link!r}; links: {choices(self.links)}"
            )
        by_child: dict[str, Joint] = {}
        for joint in self.joints.values():
            if joint.child in by_child:
                raise ConfigError(f"URDF {self.path}: link {joint.child!r} has two parent joints")
            by_child[joint.child] = joint
        chain: list[Joint] = []
        link = tool_link
        while link in by_child:
            joint = by_child[link]
            if len(chain) > len(self.joints):
                raise ConfigError(f"URDF {self.path}: the joints above {tool_link!r} form a loop")
            self._check_chain_joint(joint)
            chain.append(joint)
            link = joint.parent
        return link, tuple(reversed(chain))

    def _check_chain_joint(self, joint: Joint) -> None:
        """A ConfigError for a joint :meth:`chain` cannot move along."""
        if joint.kind != "fixed" and joint.kind not in MOVING:
            raise ConfigError(
                f"URDF {self.path}: joint {joint.name!r} is {joint.kind}; "
                f"supported: fixed, {', '.join(MOVING)}"
            )
        if joint.mimic is not None:
            source = self.joints.get(joint.mimic[0])
            if source is None or source.mimic is not None or source.kind not in MOVING:
                raise ConfigError(
                    f"URDF {self.path}: joint {joint.name!r} mimics {joint.mimic[0]!r}, "
                    "which is not an actuated joint"
                )


def _read_bounded(path: Path) -> bytes:
    """The bytes of a regular file of at most :data:`MAX_URDF_BYTES`, or a ConfigError."""
    try:
        info = path.stat()
    except FileNotFoundError:
        raise ConfigError(f"URDF file {path} does not exist") from None
    except OSError as exc:
        raise ConfigError(f"URDF file {path} cannot be read ({exc})") from None
    if not stat.S_ISREG(info.st_mode):
        raise ConfigError(f"URDF {path} is not a regular file")
    if info.st_size > MAX_URDF_BYTES:
        raise ConfigError(f"URDF {path} is larger than {MAX_URDF_BYTES} bytes")
    try:
        with path.open("rb") as f:
            data = f.read(MAX_URDF_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"URDF file {path} cannot be read ({exc})") from None
    if len(data) > MAX_URDF_BYTES:
        raise ConfigError(f"URDF {path} is larger than {MAX_URDF_BYTES} bytes")
    return data


def _parse(path: Path, data: bytes) -> Urdf:
    """A URDF document parsed by yourdfpy, or a ConfigError naming ``path``."""
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise ConfigError(f"URDF {path} is not well-formed XML ({exc})") from None
    if root.tag != "robot":
        raise ConfigError(f"URDF {path} is not a URDF (its root element is <{root.tag}>)")
    import yourdfpy  # here: 0.5 s of trimesh, only for arms with a URDF

    try:
        model = yourdfpy.URDF.load(
            io.BytesIO(data),
            load_meshes=False,
            build_scene_graph=True,
            build_collision_scene_graph=False,
            load_collision_meshes=False,
        )
        joints = {str(j.name): _joint(j) for j in model.robot.joints}
        links = {str(link.name) for link in model.robot.links}
    except Exception as exc:  # yourdfpy raises several types for malformed elements
        raise ConfigError(f"URDF {path} cannot be parsed ({type(exc).__name__}: {exc})") from None
    links |= {j.parent for j in joints.values()} | {j.child for j in joints.values()}
    return Urdf(path, joints, frozenset(links), model)


def _joint(j: Any) -> Joint:
    """A :class:`Joint` of a yourdfpy joint (a ``ValueError`` for a zero axis)."""
    axis = np.array([1.0, 0.0, 0.0] if j.axis is None else j.axis, float)
    norm = float(np.linalg.norm(axis))
    if j.type != "fixed" and not norm > 0.0:
        raise ValueError(f"joint {j.name!r} has a zero axis")
    lower, upper = -np.inf, np.inf
    if j.limit is not None and j.type in ("revolute", "prismatic"):
        lower = -np.inf if j.limit.lower is None else float(j.limit.lower)
        upper = np.inf if j.limit.upper is None else float(j.limit.upper)
    mimic = None
    if j.mimic is not None:
        mimic = (str(j.mimic.joint), float(j.mimic.multiplier), float(j.mimic.offset))
    origin = np.eye(4) if j.origin is None else np.array(j.origin, float)
    origin.setflags(write=False)
    axis = axis / norm if norm > 0.0 else axis
    axis.setflags(write=False)
    return Joint(
        str(j.name), str(j.type), str(j.parent), str(j.child), origin, axis, lower, upper, mimic
    )


@functools.lru_cache(maxsize=16)
def _load_cached(path: str, mtime_ns: int, size: int) -> Urdf:
    """The parsed file, once per path and version (``mtime_ns``, ``size``)."""
    del mtime_ns, size  # the cache key only
    return _parse(Path(path), _read_bounded(Path(path)))


def load_urdf(path: str | Path) -> Urdf:
    """A URDF file, parsed once per path (again when it changes on disk).

    Args:
        path: The file, or the word ``panda`` (:func:`panda_urdf`).

    Raises:
        ConfigError: The file does not exist, is not a regular file, is larger than
            :data:`MAX_URDF_BYTES`, or is not a URDF that parses (each names the file).
    """
    path = panda_urdf() if str(path) == PANDA else Path(path).expanduser()
    try:
        info = path.stat()
    except FileNotFoundError:
        raise ConfigError(f"URDF file {path} does not exist") from None
    except OSError as exc:
        raise ConfigError(f"URDF file {path} cannot be read ({exc})") from None
    return _load_cached(str(path.resolve()), info.st_mtime_ns, info.st_size)


def _substitute(value: Any, agent: str) -> Any:
    """``value`` with ``{agent}`` replaced by ``agent`` in every string in it."""
    if isinstance(value, str):
        return value.replace("{agent}", agent)
    if isinstance(value, Mapping):
        return {k: _substitute(v, agent) for k, v in value.items()}
    if isinstance(value, Sequence):
        return [_substitute(v, agent) for v in value]
    return value


class _Fields:
    """The merged configuration of one agent, read key by key with type checks."""

    def __init__(self, agent: str, data: Mapping[str, Any]) -> None:
        self.agent, self.data = agent, data

    def error(self, key: str, detail: str) -> ConfigError:
        return ConfigError(f"arm {self.agent}: {key} {detail}")

    def text(self, key: str, default: str | None = None) -> str | None:
        value = self.data.get(key)
        if value is None:
            return default
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, got {value!r}")
        return value

    def texts(self, key: str) -> tuple[str, ...] | None:
        value = self.data.get(key)
        if value is None:
            return None
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, Sequence) or not all(isinstance(v, str) for v in value):
            raise self.error(key, f"must be a list of strings, got {value!r}")
        return tuple(value)

    def number(self, key: str) -> float | None:
        value = self.data.get(key)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"must be a number, got {value!r}")
        return float(value)

    def mapping(self, key: str) -> tuple[tuple[str, str], ...]:
        value = self.data.get(key)
        if value is None:
            return ()
        if not isinstance(value, Mapping) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in value.items()
        ):
            raise self.error(key, f"must map URDF joint names to bag joint names, got {value!r}")
        return tuple(value.items())

    def choice(self, key: str, valid: Sequence[str], default: str) -> str:
        value = self.text(key, default)
        if value not in valid:
            raise self.error(key, f"is {value!r}; valid: {choices(valid)}")
        return str(value)


@dataclass(frozen=True)
class ArmSpec:
    """How one agent's arm appears in a bag (see :meth:`from_config` for the keys).

    Attributes:
        agent: Agent name.
        source: ``tf`` (the tool frame's pose on ``tf``) or ``joints`` (forward kinematics
            of the joint states through the URDF).
        urdf: The URDF file (``None``: none, ``source`` is ``tf``).
        prefix: Prepended to every URDF joint and link name in the bag.
        joints: ``(URDF joint, bag joint)`` pairs overriding ``prefix + URDF joint``.
        base_frame: ``tf`` frame of the URDF's base link (``None``: no URDF, none given).
        tool_link: URDF link (or frame name without a URDF) of the TCP.
        tool_frame: ``tf`` frame of the TCP.
        gripper_joints: Bag joint names of the fingers (empty: no gripper joints).
        closed_below: The gripper reads closed when the fingers' mean position is below
            this [m or rad] (``None`` without gripper joints).
        convention: Tool convention (one of :data:`CONVENTIONS`).
    """

    agent: str
    source: str
    urdf: Path | None
    prefix: str = ""
    joints: tuple[tuple[str, str], ...] = ()
    base_frame: str | None = None
    tool_link: str = PANDA_TOOL_LINK
    tool_frame: str = PANDA_TOOL_LINK
    gripper_joints: tuple[str, ...] = ()
    closed_below: float | None = None
    convention: str = "approach"

    def bag_joint(self, joint: str) -> str:
        """The bag's name of URDF joint ``joint``: from :attr:`joints`, else prefixed."""
        return dict(self.joints).get(joint, self.prefix + joint)

    @classmethod
    def from_config(
        cls,
        agent: str,
        data: Mapping[str, Any] | None,
        template: Mapping[str, Any] | None = None,
    ) -> ArmSpec:
        """One agent's arm from its configuration.

        ``template`` applies to every agent and ``data`` overrides it key by key; in every
        string ``{agent}`` is replaced by ``agent``. Keys (all optional):

        - ``source``: ``tf`` or ``joints`` (default ``joints`` with a URDF, else ``tf``).
        - ``urdf``: a URDF path, or ``panda`` (:func:`panda_urdf`); needed by ``joints``.
        - ``prefix``: prepended to URDF joint and link names in the bag (default ``""``).
        - ``joints``: URDF joint name -> bag joint name, overriding the prefix.
        - ``base_frame``: ``tf`` frame of the URDF's base link (default prefix + base link).
        - ``tool_link``: URDF link of the TCP (default ``panda_hand_tcp`` for the panda;
          else required, without a URDF unless ``tool_frame`` is given).
        - ``tool_frame``: ``tf`` frame of the TCP (default prefix + ``tool_link``).
        - ``gripper_joints``: bag joint names of the fingers (panda: the bag name of
          ``panda_finger_joint1``; else none).
        - ``closed_below``: closed when the fingers' mean position is below this [m or rad]
          (panda: 0.039; required with other gripper joints).
        - ``convention``: ``goc`` or ``approach`` (default ``approach``).

        Args:
            agent: Agent name.
            data: This agent's keys (``None``: none).
            template: Every agent's keys (``None``: none).

        Returns:
            The spec, its URDF parsed and checked (the file, the tool link, the joints).

        Raises:
            ConfigError: An unknown key (the message lists the valid ones), a value of the
                wrong type or not among the valid ones, ``joints`` without a URDF, a missing
                tool link, gripper joints without ``closed_below``, a ``joints`` key that is
                no URDF joint, or a URDF that cannot be used (each names the agent).
        """
        merged: dict[str, Any] = {}
        for part in (template, data):
            if part is not None and not isinstance(part, Mapping):
                raise ConfigError(f"arm {agent}: the configuration must be a mapping, got {part!r}")
            merged.update(_substitute(dict(part or {}), agent))
        if isinstance(merged.get("urdf"), os.PathLike):
            merged["urdf"] = os.fspath(merged["urdf"])
        unknown = sorted(set(merged) - set(KEYS))
        if unknown:
            raise ConfigError(
                f"arm {agent}: unknown key(s) {', '.join(map(str, unknown))}; "
                f"valid: {choices(KEYS)}"
            )
        try:
            return _build(_Fields(agent, merged))
        except ConfigError as exc:
            if str(exc).startswith(f"arm {agent}:"):
                raise
            raise ConfigError(f"arm {agent}: {exc}") from None


def arm_specs(
    agents: Sequence[str],
    arm: Mapping[str, Any] | None,
    arms: Mapping[str, Mapping[str, Any] | None] | None,
    key: str = "replay",
) -> dict[str, ArmSpec]:
    """Each agent's spec from a template (``arm``) and per-agent keys over it (``arms``).

    Agents neither names are left out (read the project's way); none at all without both.

    Args:
        agents: The task's agent names.
        arm: Keys for every agent (``{agent}`` stands for its name), or ``None``.
        arms: Agent -> its keys over ``arm``, or ``None``.
        key: The configuration node the keys come from, for messages (``replay``, ``env``).

    Raises:
        ConfigError: ``arms`` names an agent the task does not have, or a bad key.
    """
    arms = dict(arms or {})
    unknown = sorted(set(arms) - set(agents))
    if unknown:
        raise ConfigError(
            f"{key}.arms: agent(s) {unknown} not in the task; valid: {choices(agents)}"
        )
    return {a: ArmSpec.from_config(a, arms.get(a), arm) for a in agents if arm or a in arms}


def _build(f: _Fields) -> ArmSpec:
    """The spec of checked fields (see :meth:`ArmSpec.from_config`)."""
    word = f.text("urdf")
    panda = word == PANDA
    urdf = load_urdf(word) if word is not None else None
    source = f.choice("source", SOURCES, "joints" if urdf is not None else "tf")
    if source == "joints" and urdf is None:
        raise f.error("source", "is joints, which needs a urdf")
    prefix = str(f.text("prefix", ""))
    tool_link = f.text("tool_link", PANDA_TOOL_LINK if panda else None)
    tool_frame = f.text("tool_frame")
    if tool_link is None and (urdf is not None or tool_frame is None):
        raise f.error("tool_link", "is required (the URDF link or tf frame of the TCP)")
    base_frame = f.text("base_frame")
    joints = f.mapping("joints")
    if urdf is not None:
        root, _ = urdf.chain(str(tool_link))
        base_frame = prefix + root if base_frame is None else base_frame
        unknown = sorted(set(dict(joints)) - set(urdf.joints))
        if unknown:
            raise f.error(
                "joints", f"names no joint {unknown} of {urdf.path}; joints: {choices(urdf.joints)}"
            )
    spec = ArmSpec(
        agent=f.agent,
        source=source,
        urdf=None if urdf is None else urdf.path,
        prefix=prefix,
        joints=joints,
        base_frame=base_frame,
        tool_link=str(tool_link if tool_link is not None else tool_frame),
        tool_frame=tool_frame if tool_frame is not None else prefix + str(tool_link),
        convention=f.choice("convention", CONVENTIONS, "approach"),
    )
    return _with_gripper(f, spec, panda)


def _with_gripper(f: _Fields, spec: ArmSpec, panda: bool) -> ArmSpec:
    """``spec`` with its gripper joints and threshold (the Panda's by default)."""
    fingers = f.texts("gripper_joints")
    if fingers is None:
        fingers = tuple(spec.bag_joint(j) for j in PANDA_FINGERS) if panda else ()
    closed_below = f.number("closed_below")
    if closed_below is None and panda:
        closed_below = PANDA_CLOSED_BELOW
    if fingers and closed_below is None:
        raise f.error("closed_below", f"is required with gripper_joints {list(fingers)}")
    return dataclasses.replace(spec, gripper_joints=fingers, closed_below=closed_below)


def _actuated(urdf: Urdf, chain: Sequence[Joint]) -> list[Joint]:
    """The joints a chain moves by, in chain order: its own, or those its mimic joints follow."""
    out: list[Joint] = []
    for joint in chain:
        if joint.kind not in MOVING:
            continue
        source = joint if joint.mimic is None else urdf.joints[joint.mimic[0]]
        if all(j.name != source.name for j in out):
            out.append(source)
    return out


class ArmModel:
    """The kinematics of one agent's arm (see the module docstring).

    Args:
        spec: The arm's mapping.

    Attributes:
        spec: The arm's mapping.
        base_link: URDF root link (``None`` without a URDF).
        chain: Joints from ``base_link`` to the tool link, root first (empty without one).
        bag_joints: Bag names of the joints the chain moves by, in chain order.
        lower: ``(n,)`` their lower limits [rad or m].
        upper: ``(n,)`` their upper limits [rad or m].

    Raises:
        ConfigError: The spec's URDF cannot be used (see :func:`load_urdf`).
    """

    def __init__(self, spec: ArmSpec) -> None:
        self.spec = spec
        self.base_link: str | None = None
        self.chain: tuple[Joint, ...] = ()
        self.urdf: Urdf | None = None
        actuated: list[Joint] = []
        if spec.urdf is not None:
            self.urdf = urdf = load_urdf(spec.urdf)
            self.base_link, self.chain = urdf.chain(spec.tool_link)
            actuated = _actuated(urdf, self.chain)
        self._index = {j.name: i for i, j in enumerate(actuated)}
        self.urdf_joints = tuple(j.name for j in actuated)
        self.bag_joints = tuple(spec.bag_joint(j.name) for j in actuated)
        self.lower = np.array([j.lower for j in actuated], float)
        self.upper = np.array([j.upper for j in actuated], float)

    def require_urdf(self) -> None:
        """Nothing for an arm with a URDF.

        Raises:
            GocError: The arm has none (its tool pose comes from ``tf``; the message names
                the agent and the tool frame).
        """
        if self.spec.urdf is None:
            raise GocError(
                f"arm {self.spec.agent} has no urdf: its tool pose comes from tf frame "
                f"{self.spec.tool_frame}"
            )

    def values(self, positions: Mapping[str, float]) -> np.ndarray:
        """``(n,)`` the positions of :attr:`bag_joints` [rad or m].

        Raises:
            GocError: A joint of the arm is missing from ``positions`` (the message names
                the agent, the missing joints and those present), or the arm has no URDF.
        """
        self.require_urdf()
        missing = [n for n in self.bag_joints if n not in positions]
        if missing:
            raise GocError(
                f"arm {self.spec.agent}: joint state lacks {', '.join(missing)}; "
                f"present: {choices(positions)}"
            )
        return np.array([float(positions[n]) for n in self.bag_joints])

    def local_transforms(self, values: np.ndarray) -> list[np.ndarray]:
        """``(4, 4)`` every chain joint's child in its parent frame (:meth:`values` order)."""
        out = []
        for joint in self.chain:
            if joint.kind == "fixed":
                out.append(joint.origin)
                continue
            name, k, offset = joint.mimic if joint.mimic is not None else (joint.name, 1.0, 0.0)
            out.append(joint.motion(k * values[self._index[name]] + offset))
        return out

    def forward(self, values: np.ndarray) -> np.ndarray:
        """``(4, 4)`` the tool link in the base link frame at ``values`` (:meth:`values`).

        Composed along :attr:`chain` (what :func:`chain_transforms` and :meth:`jacobian`
        use); :meth:`tool_in_base`, which the replay reads arms with, is yourdfpy's.
        """
        pose = np.eye(4)
        for local in self.local_transforms(values):
            pose = pose @ local
        return pose

    def jacobian(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The tool pose and ``(6, n)`` its geometric Jacobian in the base frame.

        Column ``i``: ``[w x (p - o); w]`` for a revolute joint with world axis ``w`` at
        ``o``, ``[w; 0]`` for a prismatic one (mimic joints add ``multiplier`` times theirs
        to their source's column); ``p`` the tool position [m].

        Returns:
            ``(4, 4)`` tool pose and ``(6, n)``: rows 0-2 d p / d values [m/rad or 1],
            rows 3-5 the angular velocity per unit joint speed [rad/rad; 0 for prismatic].
        """
        pose = np.eye(4)
        axes: list[tuple[int, float, str, np.ndarray, np.ndarray]] = []
        for joint, local in zip(self.chain, self.local_transforms(values), strict=True):
            if joint.kind in MOVING:
                at = pose @ joint.origin
                name, k, _ = joint.mimic if joint.mimic is not None else (joint.name, 1.0, 0.0)
                axes.append((self._index[name], k, joint.kind, at[:3, :3] @ joint.axis, at[:3, 3]))
            pose = pose @ local
        jac = np.zeros((6, len(self.bag_joints)))
        for i, k, kind, w, o in axes:
            if kind == "prismatic":
                jac[:3, i] += k * w
            else:
                jac[:3, i] += k * np.cross(w, pose[:3, 3] - o)
                jac[3:, i] += k * w
        return pose, jac

    def tool_in_base(self, positions: Mapping[str, float]) -> np.ndarray:
        """``(3, 4)`` ``[R | t]`` of the tool link in the base link frame (``t`` [m]).

        Args:
            positions: Bag joint name -> position [rad or m] (other joints are ignored).

        Raises:
            GocError: See :meth:`values`.
        """
        values = dict(zip(self.urdf_joints, self.values(positions), strict=True))
        assert self.urdf is not None and self.base_link is not None  # values() checked
        return self.urdf.forward(values, self.spec.tool_link, self.base_link)[:3]

    def gripper_closed(self, positions: Mapping[str, float]) -> bool | None:
        """Whether the fingers' mean position is below ``closed_below``.

        Args:
            positions: Bag joint name -> position [m or rad].

        Returns:
            ``None`` when none of the spec's gripper joints is in ``positions``.
        """
        present = [float(positions[n]) for n in self.spec.gripper_joints if n in positions]
        if not present or self.spec.closed_below is None:
            return None
        return bool(np.mean(present) < self.spec.closed_below)

    def state(
        self, base_pose: np.ndarray, positions: Mapping[str, float]
    ) -> tuple[np.ndarray, np.ndarray]:
        """``q = (x, y, z, theta)`` and ``R`` of the tool in the world frame.

        Args:
            base_pose: ``(3, 4)`` ``[R_b | t_b]`` of the base link in the world frame [m].
            positions: Bag joint name -> position [rad or m].

        Returns:
            ``q`` ``(4,)``: ``t = R_b t_tool + t_b`` [m] and ``theta`` [rad] of
            ``R = R_b R_tool`` by the spec's convention; and ``R`` ``(3, 3)``.

        Raises:
            GocError: See :meth:`values`.
        """
        base = np.asarray(base_pose, float)
        tool = self.tool_in_base(positions)
        world = np.hstack(
            [base[:3, :3] @ tool[:, :3], (base[:3, :3] @ tool[:, 3] + base[:3, 3])[:, None]]
        )
        return tool_state(world, self.spec.convention)


def chain_transforms(
    model: ArmModel, positions: Mapping[str, float]
) -> list[tuple[str, str, np.ndarray]]:
    """The link-to-parent transforms robot_state_publisher would put on ``/tf``.

    Multiplied in order they give :meth:`ArmModel.tool_in_base`. Links are named
    ``prefix + link``, except the first parent (``base_frame``) and the last child
    (``tool_frame``).

    Args:
        model: The arm.
        positions: Bag joint name -> position [rad or m].

    Returns:
        ``(parent, child, (3, 4) [R | t] of child in parent)`` for every joint from the
        base link to the tool link (fixed joints: their fixed origin).

    Raises:
        GocError: See :meth:`ArmModel.values`.
    """
    spec = model.spec
    locals_ = model.local_transforms(model.values(positions))
    out = []
    for i, (joint, local) in enumerate(zip(model.chain, locals_, strict=True)):
        parent = spec.base_frame if i == 0 and spec.base_frame else spec.prefix + joint.parent
        child = spec.tool_frame if i == len(model.chain) - 1 else spec.prefix + joint.child
        out.append((parent, child, local[:3].copy()))
    return out


def _pose_error(pose: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """Position error [m] and rotation angle of ``R^T R*`` [rad] between two poses."""
    dp = float(np.linalg.norm(pose[:3, 3] - target[:3, 3]))
    cos = (np.trace(pose[:3, :3].T @ target[:3, :3]) - 1.0) / 2.0
    return dp, float(np.arccos(np.clip(cos, -1.0, 1.0)))


def _seed_values(model: ArmModel, seed: Mapping[str, float]) -> np.ndarray:
    """The seed's joint values (missing: mid-range, or 0 unbounded), strictly inside limits."""
    mid = np.where(np.isfinite(model.lower + model.upper), (model.lower + model.upper) / 2, 0.0)
    x = np.array([float(seed.get(n, m)) for n, m in zip(model.bag_joints, mid, strict=True)])
    span = np.where(np.isfinite(model.upper - model.lower), model.upper - model.lower, 1.0)
    return np.clip(x, model.lower + 1e-9 * span, model.upper - 1e-9 * span)


def _solve(model: ArmModel, target: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """Least squares on ``[p - p*; s (R - R*)]`` (``s`` :data:`ORIENTATION_SCALE`) from ``x0``.

    The Jacobian is exact: ``d p`` from :meth:`ArmModel.jacobian`, ``d R = [w]_x R``.
    """
    from scipy.optimize import least_squares  # here: 0.4 s, only for recorders and tests

    def residual(x: np.ndarray) -> np.ndarray:
        pose = model.forward(x)
        rot = ORIENTATION_SCALE * (pose[:3, :3] - target[:3, :3]).ravel()
        return np.concatenate([pose[:3, 3] - target[:3, 3], rot])

    def jac(x: np.ndarray) -> np.ndarray:
        pose, j = model.jacobian(x)
        drot = [(_skew(w) @ pose[:3, :3]).ravel() for w in j[3:].T]
        return np.vstack([j[:3], ORIENTATION_SCALE * np.array(drot).T])

    bounds = (model.lower, model.upper)
    fit = least_squares(residual, x0, jac=jac, bounds=bounds, xtol=1e-14, ftol=1e-14, gtol=1e-14)
    return fit.x


def ik(
    model: ArmModel,
    target_pose: np.ndarray,
    seed: Mapping[str, float] | None = None,
    restarts: int = 8,
) -> dict[str, float]:
    """Joint positions that put the tool at ``target_pose`` (numerical, within the limits).

    Solved by least squares from ``seed``, then from up to ``restarts`` random
    configurations within the limits (a fixed random sequence: the same answer every time).

    Args:
        model: The arm.
        target_pose: ``(3, 4)`` or ``(4, 4)`` ``[R* | p*]`` of the tool link in the base
            link frame [m].
        seed: Bag joint name -> starting position [rad or m] (missing: mid-range).
        restarts: Random restarts after the seed.

    Returns:
        ``seed`` with the arm's joints (:attr:`ArmModel.bag_joints`) set to the solution.

    Raises:
        GocError: No solution within :data:`IK_POSITION_TOL` [m] and :data:`IK_ANGLE_TOL`
            [rad] (the message names the agent, the target and the best errors), or the
            arm has no URDF.
    """
    seed = dict(seed or {})
    target = np.asarray(target_pose, float)
    model.require_urdf()
    x0 = _seed_values(model, seed)
    rng = np.random.default_rng(0)
    low = np.where(np.isfinite(model.lower), model.lower, -np.pi)
    high = np.where(np.isfinite(model.upper), model.upper, np.pi)
    best = (np.inf, np.inf)
    for attempt in range(restarts + 1):
        start = x0 if attempt == 0 else rng.uniform(low, high)
        x = _solve(model, target, start) if start.size else start
        err = _pose_error(model.forward(x), target)
        if err[0] <= IK_POSITION_TOL and err[1] <= IK_ANGLE_TOL:
            return {**seed, **dict(zip(model.bag_joints, map(float, x), strict=True))}
        best = min(best, err)
    raise GocError(
        f"arm {model.spec.agent}: ik cannot reach tool position {target[:3, 3].tolist()} "
        f"(best error {best[0]:.3g} m, {best[1]:.3g} rad after {restarts + 1} tries)"
    )

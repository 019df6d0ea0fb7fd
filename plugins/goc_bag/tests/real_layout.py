"""Bags laid out as a real cell records them, written with rosbags' own writer (not goc_bag's).

The content comes from a recording of the kinematic world (read back with rosbags'
``AnyReader``); the layout is the ROS 2 RealSense driver's (``realsense2_camera`` with
``camera_namespace:=camera camera_name:=camera``: ``/camera/camera/color/image_raw``,
``.../aligned_depth_to_color/image_raw``, ``.../color/camera_info``, the vendor topics
``.../extrinsics/depth_to_color`` and ``.../color/metadata``, the optical frame under
``camera_link -> camera_color_frame`` on ``/tf_static``) and ``robot_state_publisher``'s
(the arms on ``/joint_states`` and as chains of links on ``/tf``). :class:`Layout` names
what differs from the source, one real-world trait at a time.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from goc_bag.arms import ArmModel, ArmSpec, ik, rotation_of
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

VENDOR = {
    "realsense2_camera_msgs/msg/Extrinsics": "float64[9] rotation\nfloat64[3] translation\n",
    "realsense2_camera_msgs/msg/Metadata": "std_msgs/Header header\nstring json_data\n",
}
"""The RealSense driver's own message types (published by default; no replay needs them)."""
OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Rotation of an optical frame (z forward, x right, y down) in its camera frame (x forward)."""
BASES = {"left": (-0.55, -0.3), "right": (-0.55, 0.3)}
"""Where each Panda's base stands [m] (facing +x) in the ``urdf`` arm layout."""
OPEN, SHUT = 0.04, 0.02
"""A Panda finger joint open, and closed on a 4 cm cube [m]."""


@dataclass(frozen=True)
class Layout:
    """What the written bag does differently from the source (one trait each).

    Attributes:
        color: ``rgb8``, ``bgr8`` (raw) or ``jpeg`` (``CompressedImage`` on ``/compressed``).
        depth: ``16UC1`` (raw) or ``compressedDepth`` (png, on ``/compressedDepth``).
        depth_lag_ns: Depth stamped this much after its colour frame, and logged after it.
        drop_color: Indices of colour frames left out (their depth frames stay).
        epoch_ns: Added to every stamp (a driver's are wall-clock: ~1.7e18 ns).
        arm: ``goc`` (the source's joints), ``chain`` (the tool through a five-link tf
            chain, real arms' tool convention) or ``urdf`` (Panda joint states only).
        distortion: ``plumb_bob`` coefficients the images are distorted with (empty: none).
        vendor: Write the driver's vendor topics.
        tail: Frames the camera goes on streaming after the recording's last step (the
            scene at rest), so that a decision the last frames lead to is still made.
    """

    color: str = "rgb8"
    depth: str = "16UC1"
    depth_lag_ns: int = 0
    drop_color: tuple[int, ...] = ()
    epoch_ns: int = 0
    arm: str = "goc"
    distortion: tuple[float, ...] = ()
    vendor: bool = True
    tail: int = 10


@dataclass
class Source:
    """The recording's content, one entry per step (all topics share the stamps)."""

    stamps: list[int] = field(default_factory=list)
    rgb: list[np.ndarray] = field(default_factory=list)
    depth_mm: list[np.ndarray] = field(default_factory=list)
    joints: list[dict[str, float]] = field(default_factory=list)
    k: np.ndarray = field(default_factory=lambda: np.eye(3))
    camera_pose: np.ndarray = field(default_factory=lambda: np.eye(4))


def read_source(path: Path) -> Source:
    """The recording at ``path`` (a goc ``realsense`` profile bag, camera ``front``)."""
    src = Source()
    with AnyReader([path]) as reader:
        for conn, stamp, raw in reader.messages():
            m = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/front/color/image_raw":
                src.stamps.append(stamp)
                src.rgb.append(np.asarray(m.data, np.uint8).reshape(m.height, m.width, 3))
            elif conn.topic == "/front/aligned_depth_to_color/image_raw":
                src.depth_mm.append(
                    np.frombuffer(bytes(m.data), "<u2").reshape(m.height, m.width).copy()
                )
            elif conn.topic == "/joint_states":
                src.joints.append(dict(zip(m.name, m.position, strict=True)))
            elif conn.topic == "/front/color/camera_info":
                src.k = np.asarray(m.k, float).reshape(3, 3)
            elif conn.topic == "/tf_static":
                src.camera_pose = _matrix(m.transforms[0].transform)
    return src


def _matrix(tf: Any) -> np.ndarray:
    x, y, z, w = tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = r, [tf.translation.x, tf.translation.y, tf.translation.z]
    return out


def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(4)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


class RealBag:
    """Writes one bag in the real layout with rosbags' writer (see the module docstring)."""

    def __init__(self, path: Path, layout: Layout) -> None:
        self.layout = layout
        self.store = get_typestore(Stores.ROS2_HUMBLE)
        for name, text in VENDOR.items():
            self.store.register(get_types_from_msg(text, name))
        self.T = self.store.types
        self.writer = Writer(path, version=8, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.conns: dict[str, Any] = {}

    def write(self, topic: str, message: Any, log_ns: int) -> None:
        if topic not in self.conns:
            self.conns[topic] = self.writer.add_connection(
                topic, message.__msgtype__, typestore=self.store
            )
        self.writer.write(
            self.conns[topic], log_ns, self.store.serialize_cdr(message, message.__msgtype__)
        )

    def close(self) -> None:
        self.writer.close()

    def header(self, stamp: int, frame: str) -> Any:
        sec, nsec = divmod(int(stamp), 1_000_000_000)
        time = self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
        return self.T["std_msgs/msg/Header"](stamp=time, frame_id=frame)

    def transform(self, parent: str, child: str, pose: np.ndarray, stamp: int) -> Any:
        q = _quaternion(pose[:3, :3])
        types = self.T
        return types["geometry_msgs/msg/TransformStamped"](
            header=self.header(stamp, parent),
            child_frame_id=child,
            transform=types["geometry_msgs/msg/Transform"](
                translation=types["geometry_msgs/msg/Vector3"](
                    x=pose[0, 3], y=pose[1, 3], z=pose[2, 3]
                ),
                rotation=types["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
            ),
        )

    def tf(self, transforms: list[Any]) -> Any:
        return self.T["tf2_msgs/msg/TFMessage"](transforms=transforms)

    def image(self, pixels: np.ndarray, encoding: str, stamp: int) -> Any:
        data = np.ascontiguousarray(pixels)
        h, w = data.shape[:2]
        return self.T["sensor_msgs/msg/Image"](
            header=self.header(stamp, "camera_color_optical_frame"),
            height=h,
            width=w,
            encoding=encoding,
            is_bigendian=0,
            step=data.nbytes // h,
            data=data.view(np.uint8).reshape(-1),
        )

    def compressed(self, fmt: str, data: bytes, stamp: int) -> Any:
        return self.T["sensor_msgs/msg/CompressedImage"](
            header=self.header(stamp, "camera_color_optical_frame"),
            format=fmt,
            data=np.frombuffer(data, np.uint8),
        )


def _quaternion(r: np.ndarray) -> np.ndarray:
    """``(x, y, z, w)`` of a rotation matrix (via its axis and angle, numpy only)."""
    w = np.sqrt(max(0.0, 1.0 + np.trace(r))) / 2.0
    if w > 1e-6:
        v = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / (4.0 * w)
        return np.array([*v, w])
    axis = int(np.argmax(np.diag(r)))
    b, c = (axis + 1) % 3, (axis + 2) % 3
    s = np.sqrt(max(0.0, 1.0 + r[axis, axis] - r[b, b] - r[c, c])) * 2.0
    v = np.zeros(3)
    v[axis], v[b], v[c] = s / 4.0, (r[b, axis] + r[axis, b]) / s, (r[c, axis] + r[axis, c]) / s
    return np.array([*v, (r[c, b] - r[b, c]) / s])


def distort(src: Source, d: tuple[float, ...]) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """The source's images as a lens with ``plumb_bob`` coefficients ``d`` would see them.

    Each pixel of the distorted image samples the pinhole image where
    ``cv2.undistortPoints`` puts it (colour bilinear, depth nearest).
    """
    h, w = src.rgb[0].shape[:2]
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], axis=1)[:, None, :]
    ideal = cv2.undistortPoints(pts, src.k, np.asarray(d, float), P=src.k).reshape(h, w, 2)
    mx, my = ideal[..., 0].astype(np.float32), ideal[..., 1].astype(np.float32)
    for rgb, mm in zip(src.rgb, src.depth_mm, strict=True):
        yield (
            cv2.remap(rgb, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT),
            cv2.remap(mm, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT),
        )


def with_tail(src: Source, frames: int) -> Source:
    """``src`` with its last step repeated ``frames`` times at the recording's frame period."""
    if frames <= 0:
        return src
    period = src.stamps[-1] - src.stamps[-2]
    extra = [src.stamps[-1] + period * (i + 1) for i in range(frames)]
    return Source(
        [*src.stamps, *extra],
        [*src.rgb, *[src.rgb[-1]] * frames],
        [*src.depth_mm, *[src.depth_mm[-1]] * frames],
        [*src.joints, *[src.joints[-1]] * frames],
        src.k,
        src.camera_pose,
    )


def write_real_bag(src: Source, path: Path, layout: Layout) -> Path:
    """Write ``src`` as a rosbag2 directory at ``path`` in the real layout (``layout``)."""
    src = with_tail(src, layout.tail)
    bag = RealBag(path, layout)
    images = (
        distort(src, layout.distortion)
        if layout.distortion
        else zip(src.rgb, src.depth_mm, strict=True)
    )
    arms = _Arms(bag, layout)
    t0 = layout.epoch_ns
    _static(bag, src, arms, t0)
    for k, (stamp, (rgb, mm), joints) in enumerate(
        zip(src.stamps, images, src.joints, strict=True)
    ):
        s = t0 + stamp
        if k not in layout.drop_color:
            _color(bag, rgb, s)
        _camera_info(bag, src, s)
        if layout.vendor:
            meta = bag.T["realsense2_camera_msgs/msg/Metadata"](
                header=bag.header(s, "camera_color_optical_frame"),
                json_data=json.dumps({"frame_number": k, "actual_exposure": 8500}),
            )
            bag.write("/camera/camera/color/metadata", meta, s + 200_000)
        arms.write(joints, s)
        _depth(bag, mm, s + layout.depth_lag_ns)
    bag.close()
    return path


def _static(bag: RealBag, src: Source, arms: _Arms, t0: int) -> None:
    link_color = np.eye(4)
    link_color[:3, 3] = [0.0, 0.015, 0.0]  # the colour imager beside the camera's link
    color_optical = np.eye(4)
    color_optical[:3, :3] = OPTICAL
    world_link = src.camera_pose @ np.linalg.inv(link_color @ color_optical)
    tfs = [
        bag.transform("world", "camera_link", world_link, t0),
        bag.transform("camera_link", "camera_color_frame", link_color, t0),
        bag.transform("camera_color_frame", "camera_color_optical_frame", color_optical, t0),
        *arms.static(t0),
    ]
    bag.write("/tf_static", bag.tf(tfs), t0)
    if bag.layout.vendor:
        ext = bag.T["realsense2_camera_msgs/msg/Extrinsics"](
            rotation=np.eye(3).reshape(-1), translation=np.array([0.015, 0.0, 0.0])
        )
        bag.write("/camera/camera/extrinsics/depth_to_color", ext, t0)


def _color(bag: RealBag, rgb: np.ndarray, s: int) -> None:
    fmt = bag.layout.color
    if fmt == "jpeg":
        ok, data = cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
        assert ok
        message = bag.compressed("rgb8; jpeg compressed bgr8", data.tobytes(), s)
        bag.write("/camera/camera/color/image_raw/compressed", message, s)
    else:
        pixels = rgb[..., ::-1] if fmt == "bgr8" else rgb
        bag.write("/camera/camera/color/image_raw", bag.image(pixels, fmt, s), s)


def _depth(bag: RealBag, mm: np.ndarray, s: int) -> None:
    log_ns = s + 1_000_000  # logged after its stamp, and after its colour frame
    if bag.layout.depth == "compressedDepth":
        ok, png = cv2.imencode(".png", mm.astype(np.uint16))
        assert ok
        header = np.array([0], "<i4").tobytes() + np.zeros(2, "<f4").tobytes()
        message = bag.compressed("16UC1; compressedDepth png", header + png.tobytes(), s)
        bag.write(
            "/camera/camera/aligned_depth_to_color/image_raw/compressedDepth", message, log_ns
        )
    else:
        image = bag.image(mm.astype("<u2"), "16UC1", s)
        bag.write("/camera/camera/aligned_depth_to_color/image_raw", image, log_ns)


def _camera_info(bag: RealBag, src: Source, s: int) -> None:
    d = np.asarray(bag.layout.distortion or (0.0,) * 5, float)
    p = np.hstack([src.k, np.zeros((3, 1))])
    h, w = src.rgb[0].shape[:2]
    info = bag.T["sensor_msgs/msg/CameraInfo"](
        header=bag.header(s, "camera_color_optical_frame"),
        height=h,
        width=w,
        distortion_model="plumb_bob",
        d=d,
        k=src.k.reshape(-1),
        r=np.eye(3).reshape(-1),
        p=p.reshape(-1),
        binning_x=0,
        binning_y=0,
        roi=bag.T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        ),
    )
    bag.write("/camera/camera/color/camera_info", info, s + 100_000)


class _Arms:
    """The arms as ``robot_state_publisher`` and a joint state driver publish them."""

    def __init__(self, bag: RealBag, layout: Layout) -> None:
        self.bag, self.layout = bag, layout
        self.models = {
            a: ArmModel(ArmSpec.from_config(a, {"urdf": "panda", "prefix": f"{a}_"})) for a in BASES
        }
        self.seeds: dict[str, dict[str, float]] = {}

    def static(self, t0: int) -> list[Any]:
        if self.layout.arm == "urdf":
            return [self.bag.transform("world", f"{a}_panda_link0", _base(a), t0) for a in BASES]
        if self.layout.arm == "chain":
            return [self.bag.transform("world", f"{a}_base_link", _base(a), t0) for a in BASES]
        return []

    def write(self, joints: dict[str, float], s: int) -> None:
        bag = self.bag
        if self.layout.arm == "goc":
            names = sorted(joints)
            msg = bag.T["sensor_msgs/msg/JointState"](
                header=bag.header(s, ""),
                name=names,
                position=np.array([joints[n] for n in names]),
                velocity=np.zeros(0),
                effort=np.zeros(0),
            )
            bag.write("/joint_states", msg, s)
            tools = [
                bag.transform("world", f"{a}/tool", self._tool(joints, a, "goc"), s) for a in BASES
            ]
            bag.write("/tf", bag.tf(tools), s)
        elif self.layout.arm == "chain":
            bag.write("/tf", bag.tf([t for a in BASES for t in self._chain(joints, a, s)]), s)
            self._fingers(joints, s)
        else:
            self._panda(joints, s)

    def _tool(self, joints: dict[str, float], agent: str, convention: str) -> np.ndarray:
        pose = np.eye(4)
        pose[:3, :3] = rotation_of(joints[f"{agent}/theta"], convention)
        pose[:3, 3] = [joints[f"{agent}/{axis}"] for axis in "xyz"]
        return pose

    def _chain(self, joints: dict[str, float], agent: str, s: int) -> list[Any]:
        """``{agent}_base_link -> link1 -> link2 -> link3 -> tool0``: links that move."""
        bag = self.bag
        phase = s * 1e-9
        poses = [_rot(2, 0.3 + phase) @ _lift(0.33), _rot(1, -0.4 + 0.2 * phase) @ _lift(0.3)]
        poses.append(_rot(0, 0.1 * phase) @ _lift(0.25))
        above = _base(agent) @ poses[0] @ poses[1] @ poses[2]
        last = np.linalg.inv(above) @ self._tool(joints, agent, "approach")
        names = [f"{agent}_base_link", *(f"{agent}_link{i}" for i in (1, 2, 3)), f"{agent}_tool0"]
        return [
            bag.transform(names[i], names[i + 1], pose, s) for i, pose in enumerate([*poses, last])
        ]

    def _fingers(
        self, joints: dict[str, float], s: int, extra: dict[str, float] | None = None
    ) -> None:
        values = dict(extra or {})
        for a in BASES:
            finger = SHUT if joints[f"{a}/gripper"] > 0.5 else OPEN
            values |= {f"{a}_panda_finger_joint1": finger, f"{a}_panda_finger_joint2": finger}
        names = sorted(values)
        msg = self.bag.T["sensor_msgs/msg/JointState"](
            header=self.bag.header(s, ""),
            name=names,
            position=np.array([values[n] for n in names]),
            velocity=np.zeros(0),
            effort=np.zeros(0),
        )
        self.bag.write("/joint_states", msg, s)

    def _panda(self, joints: dict[str, float], s: int) -> None:
        values: dict[str, float] = {}
        for a, model in self.models.items():
            target = np.linalg.inv(_base(a)) @ self._tool(joints, a, "approach")
            seed = self.seeds.get(a) or _home(model)
            self.seeds[a] = ik(model, target[:3, :], seed)
            values |= {n: self.seeds[a][n] for n in model.bag_joints}
        self._fingers(joints, s, values)


def _base(agent: str) -> np.ndarray:
    out = np.eye(4)
    out[:2, 3] = BASES[agent]
    return out


def _lift(z: float) -> np.ndarray:
    out = np.eye(4)
    out[2, 3] = z
    return out


def _home(model: ArmModel) -> dict[str, float]:
    """A Panda's ready pose (TCP down in front of the base) as the first IK seed."""
    ready = (0.0, 0.2, 0.0, -2.2, 0.0, 2.4, 0.785)
    return dict(zip(model.bag_joints, ready, strict=False))

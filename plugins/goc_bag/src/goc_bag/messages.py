"""numpy arrays <-> standard ROS 2 messages (rosbags' Humble type store, CDR encoding).

Images: ``rgb8`` ``(H, W, 3)`` uint8; depth ``32FC1`` [m] or ``16UC1`` [mm] (RealSense),
decoded to float64 [m] with 0 = no return (NaN and inf of a ``32FC1`` image too); object ids
``32SC1``. A pose ``[R | t]`` of a child frame in its parent (``p_parent = R p_child + t``)
is a ``geometry_msgs/TransformStamped`` with the unit quaternion ``(x, y, z, w)`` of ``R``.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from rosbags.typesys import Stores, get_typestore

from goc_framework.errors import GocError
from goc_framework.model.geometry import quat_to_matrix

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
T = TYPESTORE.types

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
JOINT_STATE = "sensor_msgs/msg/JointState"
TF = "tf2_msgs/msg/TFMessage"
STRING = "std_msgs/msg/String"
FLOAT64 = "std_msgs/msg/Float64"

MM = 1e-3
"""Metres per millimetre (a ``16UC1`` depth unit)."""
ENCODINGS = {"rgb8": (np.uint8, 3), "32FC1": (np.float32, 1), "16UC1": (np.uint16, 1)}
ENCODINGS |= {"32SC1": (np.int32, 1), "mono8": (np.uint8, 1), "bgr8": (np.uint8, 3)}
"""Image encodings read and written: encoding -> (element type, channels)."""


def serialize(msg: Any) -> bytes:
    """CDR bytes of a message."""
    return bytes(TYPESTORE.serialize_cdr(msg, msg.__msgtype__))


def deserialize(raw: bytes, msgtype: str) -> Any:
    """A message from its CDR bytes."""
    return TYPESTORE.deserialize_cdr(raw, msgtype)


def header(stamp_ns: int, frame_id: str) -> Any:
    """A ``std_msgs/Header`` at ``stamp_ns`` [ns]."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame_id
    )


def image(array: np.ndarray, encoding: str, stamp_ns: int, frame_id: str) -> Any:
    """A ``sensor_msgs/Image`` holding ``array`` (converted to the encoding's type)."""
    dtype, channels = ENCODINGS[encoding]
    data = np.ascontiguousarray(array, dtype=np.dtype(dtype).newbyteorder("<"))
    h, w = data.shape[:2]
    return T[IMAGE](
        header=header(stamp_ns, frame_id),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=w * channels * data.itemsize,
        data=data.view(np.uint8).reshape(-1),
    )


def image_array(msg: Any) -> np.ndarray:
    """The pixels of a ``sensor_msgs/Image``: ``(H, W)`` or ``(H, W, C)``.

    Raises:
        GocError: An encoding not in :data:`ENCODINGS`, or a data size that does not fit.
    """
    if msg.encoding not in ENCODINGS:
        raise GocError(
            f"image encoding {msg.encoding!r} (frame {msg.header.frame_id!r}) not supported; "
            f"valid: {', '.join(ENCODINGS)}"
        )
    dtype, channels = ENCODINGS[msg.encoding]
    order: Literal[">", "<"] = ">" if msg.is_bigendian else "<"
    dt = np.dtype(dtype).newbyteorder(order)
    row = msg.width * channels * dt.itemsize
    if msg.step < row or len(msg.data) < msg.step * msg.height:
        raise GocError(
            f"image {msg.width}x{msg.height} {msg.encoding} (frame {msg.header.frame_id!r}) "
            f"has {len(msg.data)} bytes, too few"
        )
    rows = np.asarray(msg.data[: msg.step * msg.height]).reshape(msg.height, msg.step)
    pixels = rows[:, :row].copy().view(dt).reshape(msg.height, msg.width, channels)
    pixels = pixels.astype(dtype, copy=False)
    return pixels[..., 0] if channels == 1 else pixels


def rgb(msg: Any) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB from an ``rgb8`` or ``bgr8`` image."""
    pixels = image_array(msg)
    if msg.encoding == "bgr8":
        return pixels[..., ::-1].copy()
    if msg.encoding != "rgb8":
        raise GocError(f"colour image of frame {msg.header.frame_id!r} is {msg.encoding}, not rgb8")
    return pixels


def depth_encoding(depth: np.ndarray, wanted: str) -> str:
    """The encoding to write ``depth`` [m] with.

    ``auto``: ``16UC1`` when every depth is a whole number of millimetres below 65.535 m
    (a simulated RealSense; ``mm * 1e-3`` then reads back bit for bit), else ``32FC1``.
    """
    if wanted != "auto":
        return wanted
    mm = np.round(depth / MM)
    exact = np.array_equal(mm * MM, depth) and float(depth.max(initial=0.0)) < 65.535
    return "16UC1" if exact and float(depth.min(initial=0.0)) >= 0.0 else "32FC1"


def depth_image(depth: np.ndarray, encoding: str, stamp_ns: int, frame_id: str) -> Any:
    """A depth ``sensor_msgs/Image`` (``32FC1`` [m] or ``16UC1`` [mm]) of ``depth`` [m]."""
    if encoding == "16UC1":
        return image(np.round(depth / MM), "16UC1", stamp_ns, frame_id)
    if encoding != "32FC1":
        raise GocError(f"depth encoding {encoding!r}; valid: auto, 32FC1, 16UC1")
    return image(depth, "32FC1", stamp_ns, frame_id)


def depth(msg: Any) -> np.ndarray:
    """Depth [m] as float64 (0 = no return) from a ``32FC1`` or ``16UC1`` image.

    Raises:
        GocError: Another encoding.
    """
    if msg.encoding == "16UC1":
        return image_array(msg).astype(float) * MM
    if msg.encoding == "32FC1":
        d = image_array(msg).astype(float)
        d[~np.isfinite(d)] = 0.0
        return d
    raise GocError(
        f"depth image of frame {msg.header.frame_id!r} is {msg.encoding}; valid: 32FC1, 16UC1"
    )


def camera_info(intrinsic: np.ndarray, size: tuple[int, int], stamp_ns: int, frame: str) -> Any:
    """A ``sensor_msgs/CameraInfo`` of a pinhole camera without distortion.

    Args:
        intrinsic: ``K`` (3, 3).
        size: ``(height, width)`` [px].
        stamp_ns: Stamp [ns].
        frame: Optical frame id.
    """
    k = np.asarray(intrinsic, float)
    p = np.hstack([k, np.zeros((3, 1))])
    return T[CAMERA_INFO](
        header=header(stamp_ns, frame),
        height=int(size[0]),
        width=int(size[1]),
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=k.reshape(-1),
        r=np.eye(3).reshape(-1),
        p=p.reshape(-1),
        binning_x=0,
        binning_y=0,
        roi=T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        ),
    )


def quaternion(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` of a rotation matrix (Shepperd's method)."""
    m = np.asarray(rot, float)
    tr = np.trace(m)
    diag = np.diag(m)
    i = int(np.argmax([tr, *diag]))
    if i == 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    else:
        a = i - 1
        b, c = (a + 1) % 3, (a + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[a, a] - m[b, b] - m[c, c])
        q = [0.0, 0.0, 0.0, (m[c, b] - m[b, c]) / s]
        q[a], q[b], q[c] = s / 4, (m[a, b] + m[b, a]) / s, (m[a, c] + m[c, a]) / s
    out = np.asarray(q, float)
    return out / np.linalg.norm(out)


def rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a ROS quaternion ``(x, y, z, w)`` (normalised first)."""
    x, y, z, w = np.asarray(q, float)
    return quat_to_matrix(np.array([w, x, y, z]))


def transform(parent: str, child: str, pose: np.ndarray, stamp_ns: int) -> Any:
    """A ``geometry_msgs/TransformStamped`` of ``pose`` ``[R | t]`` (3, 4): child in parent."""
    pose = np.asarray(pose, float)
    qx, qy, qz, qw = quaternion(pose[:, :3])
    tx, ty, tz = pose[:, 3]
    return T["geometry_msgs/msg/TransformStamped"](
        header=header(stamp_ns, parent),
        child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=tx, y=ty, z=tz),
            rotation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        ),
    )


def pose(tf: Any) -> np.ndarray:
    """``[R | t]`` (3, 4) of a ``geometry_msgs/TransformStamped``."""
    r, t = tf.transform.rotation, tf.transform.translation
    return np.hstack([rotation(np.array([r.x, r.y, r.z, r.w])), [[t.x], [t.y], [t.z]]])


def tf_message(transforms: list[Any]) -> Any:
    """A ``tf2_msgs/TFMessage``."""
    return T[TF](transforms=transforms)


def joint_state(names: list[str], pos: np.ndarray, vel: np.ndarray, stamp_ns: int) -> Any:
    """A ``sensor_msgs/JointState`` (no efforts)."""
    return T[JOINT_STATE](
        header=header(stamp_ns, ""),
        name=list(names),
        position=np.asarray(pos, float),
        velocity=np.asarray(vel, float),
        effort=np.zeros(0),
    )


def string(text: str) -> Any:
    """A ``std_msgs/String``."""
    return T[STRING](data=text)


def float64(value: float) -> Any:
    """A ``std_msgs/Float64``."""
    return T[FLOAT64](data=float(value))


def stamp_ns(msg: Any) -> int:
    """A stamped message's header stamp [ns]."""
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)

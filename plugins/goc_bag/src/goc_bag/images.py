"""Camera images as real ROS 2 drivers publish them: raw, compressed, compressedDepth, lenses.

Colour comes as a ``sensor_msgs/Image`` (``rgb8``, ``bgr8``, ``rgba8``, ``bgra8``, ``mono8``)
or a ``sensor_msgs/CompressedImage`` from image_transport's ``compressed`` plugin (topic
suffix ``/compressed``, ``format`` like ``"rgb8; jpeg compressed bgr8"``, ``"png"``); depth as
an ``Image`` (``16UC1`` [mm], ``32FC1`` [m]) or a ``CompressedImage`` from
compressed_depth_image_transport (suffix ``/compressedDepth``, ``format`` like
``"16UC1; compressedDepth png"``): a 12-byte little-endian header ``int32 format`` (0 = PNG,
1 = RVL), ``float32 depthParam[2]``, then a 16-bit PNG of the millimetres (``16UC1``) or of
the inverse-depth quantisation ``v = A / z + B`` (``32FC1``, ``depthParam = [A, B]``).

:func:`color` returns ``(H, W, 3)`` uint8 RGB, :func:`depth` float64 [m] with 0 = no return.
Every malformed message raises :class:`~goc_framework.errors.GocError` naming its frame id
and encoding; nothing is cropped, padded or guessed. Compressed payloads are sized from
their PNG ``IHDR`` / JPEG ``SOF`` before decoding, so a small bomb cannot inflate past
:data:`MAX_PIXELS`.

:func:`camera_model` reads a ``sensor_msgs/CameraInfo`` (``plumb_bob``,
``rational_polynomial``, ``equidistant``); :func:`undistort` remaps images to the pinhole
camera with the same ``K`` (maps built once per model and image size).
"""

from __future__ import annotations

import dataclasses
import functools
import struct
from typing import Any

import cv2
import numpy as np

from goc_bag import messages as msg
from goc_framework.errors import GocError, choices

IMAGE = msg.IMAGE
COMPRESSED = "sensor_msgs/msg/CompressedImage"
MAX_PIXELS = 64_000_000
"""Largest decoded image accepted [px] (64 megapixels)."""

COLOR_ENCODINGS = {"rgb8": (3, (0, 1, 2)), "bgr8": (3, (2, 1, 0))}
COLOR_ENCODINGS |= {"rgba8": (4, (0, 1, 2)), "bgra8": (4, (2, 1, 0)), "mono8": (1, (0, 0, 0))}
"""Raw colour encodings: encoding -> (channels, source channel of R, G, B)."""
DEPTH_ENCODINGS: dict[str, np.dtype] = {"16UC1": np.dtype(np.uint16), "32FC1": np.dtype(np.float32)}
"""Raw depth encodings: encoding -> element type (``16UC1`` [mm], ``32FC1`` [m])."""
CODECS = ("jpeg", "png")
"""Codecs of a compressed colour image."""
DEPTH_HEADER = struct.Struct("<iff")
"""compressedDepth's ``ConfigHeader``: format (0 = PNG, 1 = RVL), ``depthParam[2]``."""
DEPTH_FORMATS = {0: "png", 1: "rvl"}
"""compressedDepth's compression format enum."""
DISTORTION_MODELS = {"plumb_bob": 5, "rational_polynomial": 8, "equidistant": 4}
"""Distortion models: name -> number of coefficients ``D``."""

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_JPEG_MAGIC = b"\xff\xd8\xff"
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_JPEG_BARE = {0x01, 0xD8, *range(0xD0, 0xD8)}


# --- raw images -------------------------------------------------------------------------


def _frame(m: Any) -> str:
    """The frame id of a stamped message, quoted for an error message."""
    return repr(m.header.frame_id)


def _buffer(data: Any) -> np.ndarray:
    """A message's ``data`` as a flat uint8 array (no copy when it already is one)."""
    if isinstance(data, bytes | bytearray | memoryview):
        return np.frombuffer(data, np.uint8)
    return np.asarray(data, np.uint8).reshape(-1)


def _check_pixels(width: int, height: int, what: str) -> None:
    """Refuse an empty image or one of more than :data:`MAX_PIXELS` pixels.

    Raises:
        GocError: ``width`` or ``height`` is 0, or ``width * height > MAX_PIXELS``.
    """
    if width <= 0 or height <= 0:
        raise GocError(f"{what} is empty ({width}x{height})")
    if width * height > MAX_PIXELS:
        raise GocError(f"{what} is {width}x{height}, more than {MAX_PIXELS} pixels")


def _raw(m: Any, dtype: np.dtype, channels: int) -> np.ndarray:
    """The ``(H, W, C)`` pixels of a ``sensor_msgs/Image`` after checking its layout.

    Args:
        m: The image.
        dtype: Element type of its encoding (byte order from ``is_bigendian``).
        channels: Channels of its encoding.

    Raises:
        GocError: An empty or oversized image, ``step < width * channels * itemsize``, or
            ``len(data) != step * height``.
    """
    what = f"image {m.encoding} of frame {_frame(m)}"
    _check_pixels(m.width, m.height, what)
    dt = dtype.newbyteorder(">" if m.is_bigendian else "<")
    row = m.width * channels * dt.itemsize
    if m.step < row:
        raise GocError(
            f"{what}: step {m.step} [bytes] is less than width {m.width} x {channels} channel(s)"
            f" x {dt.itemsize} byte(s) = {row}"
        )
    data = _buffer(m.data)
    if len(data) != m.step * m.height:
        raise GocError(
            f"{what}: {len(data)} bytes of data, but the header says {m.width}x{m.height} "
            f"with step {m.step} = {m.step * m.height} bytes"
        )
    rows = data.reshape(m.height, m.step)[:, :row]
    pixels = np.ascontiguousarray(rows).view(dt).reshape(m.height, m.width, channels)
    return pixels.astype(dtype, copy=False)


def _raw_color(m: Any) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB of a raw colour ``Image``."""
    if m.encoding not in COLOR_ENCODINGS:
        raise GocError(
            f"colour image of frame {_frame(m)} has encoding {m.encoding!r}; "
            f"valid: {choices(COLOR_ENCODINGS)}"
        )
    channels, order = COLOR_ENCODINGS[m.encoding]
    pixels = _raw(m, np.dtype(np.uint8), channels)
    return np.ascontiguousarray(pixels[..., list(order)])


def _raw_depth(m: Any) -> np.ndarray:
    """Depth [m] (float64, 0 = no return) of a raw ``16UC1`` or ``32FC1`` ``Image``."""
    if m.encoding not in DEPTH_ENCODINGS:
        raise GocError(
            f"depth image of frame {_frame(m)} has encoding {m.encoding!r}; "
            f"valid: {choices(DEPTH_ENCODINGS)}"
        )
    values = _raw(m, DEPTH_ENCODINGS[m.encoding], 1)[..., 0]
    if m.encoding == "16UC1":
        return values.astype(np.float64) * msg.MM
    return _metres(values.astype(np.float64))


def _metres(z: np.ndarray) -> np.ndarray:
    """``z`` [m] with NaN, inf and negative depths set to 0 (no return), in place."""
    z[~(np.isfinite(z) & (z > 0.0))] = 0.0
    return z


# --- compressed payloads ----------------------------------------------------------------


def _png_size(data: bytes) -> tuple[int, int] | None:
    """``(width, height)`` [px] from a PNG's ``IHDR``, or None without it or ``IEND``."""
    if len(data) < 24 or data[12:16] != b"IHDR" or data.rfind(b"IEND") < 24:
        return None
    width, height = struct.unpack(">II", data[16:24])
    return width, height


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """``(width, height)`` [px] from a JPEG's first ``SOF`` segment, or None without one.

    None too when no end-of-image marker follows the frame: OpenCV 4 decodes a truncated
    JPEG to a grey-filled image with only a warning.
    """
    i = 2
    while i + 3 < len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in _JPEG_BARE:
            i += 2
            continue
        if marker in (0xD9, 0xDA):  # end of image or start of scan before any frame
            return None
        if marker in _JPEG_SOF:
            if i + 9 > len(data):
                return None
            height, width = struct.unpack(">HH", data[i + 5 : i + 9])
            return (width, height) if data.find(b"\xff\xd9", i) != -1 else None
        i += 2 + struct.unpack(">H", data[i + 2 : i + 4])[0]
    return None


def _sniff(data: bytes) -> str | None:
    """The codec of a compressed payload from its magic bytes (``png``/``jpeg``), or None."""
    if data.startswith(_PNG_MAGIC):
        return "png"
    if data.startswith(_JPEG_MAGIC):
        return "jpeg"
    return None


def _decode(data: bytes, flags: int, what: str) -> np.ndarray:
    """A PNG or JPEG payload decoded by OpenCV after sizing it from its header.

    Args:
        data: The compressed bytes.
        flags: ``cv2.IMREAD_*``.
        what: The message, for errors (frame id and format).

    Raises:
        GocError: Neither PNG nor JPEG, a header without dimensions, more than
            :data:`MAX_PIXELS` pixels, or bytes OpenCV cannot decode.
    """
    codec = _sniff(data)
    if codec is None:
        raise GocError(f"{what}: payload is neither PNG nor JPEG (starts {data[:8]!r})")
    size = _png_size(data) if codec == "png" else _jpeg_size(data)
    if size is None:
        raise GocError(f"{what}: {codec} payload has no image size or is truncated")
    _check_pixels(size[0], size[1], f"{what}: {codec} payload")
    pixels = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if pixels is None or pixels.shape[1::-1] != size:
        raise GocError(f"{what}: OpenCV cannot decode the {len(data)}-byte {codec} payload")
    return pixels


def _color_codec(m: Any) -> str | None:
    """The codec a ``compressed`` ``format`` names (``jpeg``/``png``), None when it names none.

    Raises:
        GocError: A compressedDepth format, or a format naming another codec.
    """
    fmt = m.format.lower()
    if "compresseddepth" in fmt:
        raise GocError(
            f"compressed colour image of frame {_frame(m)} has format {m.format!r}: that is "
            "compressedDepth, read it with depth()"
        )
    words = set(fmt.replace(";", " ").split())
    named = {"jpeg" if w == "jpg" else w for w in words} & set(CODECS)
    if len(named) > 1 or (not named and words - {"compressed", *COLOR_ENCODINGS}):
        raise GocError(
            f"compressed colour image of frame {_frame(m)} has format {m.format!r}; "
            f"valid codecs: {choices(CODECS)}"
        )
    return named.pop() if named else None


def _compressed_color(m: Any) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB of a ``CompressedImage`` (image_transport ``compressed``)."""
    what = f"compressed colour image of frame {_frame(m)}, format {m.format!r}"
    codec = _color_codec(m)
    data = _buffer(m.data).tobytes()
    found = _sniff(data)
    if codec is not None and found is not None and found != codec:
        raise GocError(f"{what}: the format says {codec} but the payload is {found}")
    bgr = _decode(data, cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION, what)
    # image_transport decodes to BGR unless the publisher compressed an RGB buffer as is
    swapped = "compressed rgb" in m.format.split(";", 1)[-1]
    return bgr if swapped else np.ascontiguousarray(bgr[..., ::-1])


def _depth_format(m: Any) -> tuple[str, str]:
    """``(encoding, codec)`` of a compressedDepth ``format`` (codec ``""`` when unnamed).

    Raises:
        GocError: Not a compressedDepth format, an encoding other than ``16UC1``/``32FC1``,
            or a codec other than PNG (RVL is named as unsupported).
    """
    head, _, tail = m.format.partition(";")
    words = tail.split()
    if not words or words[0] != "compressedDepth":
        raise GocError(
            f"depth image of frame {_frame(m)} has format {m.format!r}, not compressedDepth "
            "(like '16UC1; compressedDepth png')"
        )
    encoding, codec = head.strip(), " ".join(words[1:]).lower()
    if encoding not in DEPTH_ENCODINGS:
        raise GocError(
            f"compressedDepth image of frame {_frame(m)}, format {m.format!r}: encoding "
            f"{encoding!r}; valid: {choices(DEPTH_ENCODINGS)}"
        )
    if codec not in ("", "png"):
        raise GocError(
            f"compressedDepth image of frame {_frame(m)}, format {m.format!r}: {codec!r} "
            "compression is not supported; supported: png"
        )
    return encoding, codec


def _compressed_depth(m: Any) -> np.ndarray:
    """Depth [m] (float64, 0 = no return) of a compressedDepth ``CompressedImage``."""
    encoding, _ = _depth_format(m)
    what = f"compressedDepth image of frame {_frame(m)}, format {m.format!r}"
    data = _buffer(m.data).tobytes()
    if len(data) < DEPTH_HEADER.size:
        raise GocError(
            f"{what}: {len(data)} bytes, shorter than the {DEPTH_HEADER.size}-byte header"
        )
    kind, quant_a, quant_b = DEPTH_HEADER.unpack_from(data)
    if kind != 0:
        name = DEPTH_FORMATS.get(kind, f"unknown ({kind})")
        raise GocError(f"{what}: header compression format {name} is not supported; valid: png")
    values = _decode(data[DEPTH_HEADER.size :], cv2.IMREAD_UNCHANGED, what)
    if values.dtype != np.uint16 or values.ndim != 2:
        raise GocError(
            f"{what}: PNG holds {values.dtype} with shape {values.shape}, not one uint16 channel"
        )
    if encoding == "16UC1":
        return values.astype(np.float64) * msg.MM
    return _inverse_depth(values, quant_a, quant_b, what)


def _inverse_depth(values: np.ndarray, quant_a: float, quant_b: float, what: str) -> np.ndarray:
    """Depth [m] of compressedDepth's ``32FC1`` quantisation ``v = A / z + B`` (``v = 0``: none).

    Raises:
        GocError: ``A`` or ``B`` not finite, or ``A <= 0``.
    """
    if not (np.isfinite(quant_a) and np.isfinite(quant_b) and quant_a > 0.0):
        raise GocError(f"{what}: bad depth quantisation A={quant_a}, B={quant_b}")
    v = values.astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(values != 0, np.float64(quant_a) / (v - np.float64(quant_b)), 0.0)
    return _metres(z)


# --- public decoding --------------------------------------------------------------------


def _msgtype(m: Any, what: str) -> str:
    """``m.__msgtype__`` when it is an ``Image`` or ``CompressedImage``.

    Raises:
        GocError: Another message type.
    """
    kind = getattr(m, "__msgtype__", type(m).__name__)
    if kind not in (IMAGE, COMPRESSED):
        raise GocError(f"{what} message is {kind}; valid: {choices((IMAGE, COMPRESSED))}")
    return kind


def color(m: Any) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB of a colour image.

    Args:
        m: A ``sensor_msgs/Image`` (``rgb8``, ``bgr8``, ``rgba8``, ``bgra8``, ``mono8``:
            alpha dropped, grey copied to R, G and B) or a ``sensor_msgs/CompressedImage``
            (JPEG or PNG, as image_transport's ``compressed`` plugin writes it).

    Returns:
        The RGB pixels, a new array.

    Raises:
        GocError: Another message type or encoding, a size that does not fit the data, a
            payload OpenCV cannot decode or larger than :data:`MAX_PIXELS`.
    """
    if _msgtype(m, "colour image") == IMAGE:
        return _raw_color(m)
    return _compressed_color(m)


def depth(m: Any) -> np.ndarray:
    """Depth [m] as float64, 0 = no return (NaN, inf and negative ``32FC1`` depths too).

    Args:
        m: A ``sensor_msgs/Image`` (``16UC1`` [mm] or ``32FC1`` [m]) or a compressedDepth
            ``sensor_msgs/CompressedImage`` (PNG).

    Returns:
        ``(H, W)`` depth [m].

    Raises:
        GocError: Another message type or encoding, a size that does not fit the data, a
            short or invalid compressedDepth header, RVL compression, a payload OpenCV cannot
            decode or larger than :data:`MAX_PIXELS`.
    """
    if _msgtype(m, "depth image") == IMAGE:
        return _raw_depth(m)
    return _compressed_depth(m)


# --- encoding (recorders, tests) --------------------------------------------------------


def compressed_color(
    rgb: np.ndarray, stamp_ns: int, frame_id: str, fmt: str = "jpeg", quality: int = 95
) -> Any:
    """A ``sensor_msgs/CompressedImage`` of ``rgb`` as image_transport's ``compressed`` writes it.

    Args:
        rgb: ``(H, W, 3)`` uint8 RGB.
        stamp_ns: Stamp [ns].
        frame_id: Optical frame id.
        fmt: ``jpeg`` or ``png``.
        quality: JPEG quality [1, 100] (ignored for PNG).

    Returns:
        The message, ``format`` ``"rgb8; jpeg compressed bgr8"`` (or ``png``).

    Raises:
        GocError: Another ``fmt``, a quality outside [1, 100], or ``rgb`` not ``(H, W, 3)``
            uint8.
    """
    if fmt not in CODECS:
        raise GocError(f"compressed colour format {fmt!r}; valid: {choices(CODECS)}")
    if not 1 <= int(quality) <= 100:
        raise GocError(f"JPEG quality {quality} outside [1, 100]")
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise GocError(
            f"colour image of frame {frame_id!r} is {rgb.dtype} {rgb.shape}, not (H, W, 3) uint8"
        )
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if fmt == "jpeg" else []
    data = _encode(np.ascontiguousarray(rgb[..., ::-1]), fmt, params, frame_id)
    return _compressed_message(f"rgb8; {fmt} compressed bgr8", data, stamp_ns, frame_id)


def compressed_depth(depth_m: np.ndarray, stamp_ns: int, frame_id: str) -> Any:
    """A compressedDepth ``CompressedImage`` (``"16UC1; compressedDepth png"``) of a depth.

    Args:
        depth_m: ``(H, W)`` depth [m]; NaN, inf and 0 are no return. Rounded to whole
            millimetres.
        stamp_ns: Stamp [ns].
        frame_id: Optical frame id.

    Returns:
        The message: header ``(0 = PNG, 0.0, 0.0)`` then a 16-bit PNG of the millimetres.

    Raises:
        GocError: ``depth_m`` not 2-D, a negative depth or one of 65.535 m or more.
    """
    z = np.asarray(depth_m, np.float64)
    if z.ndim != 2:
        raise GocError(f"depth image of frame {frame_id!r} has shape {z.shape}, not (H, W)")
    z = np.where(np.isfinite(z), z, 0.0)
    mm = np.round(z / msg.MM)
    if mm.size and (mm.min() < 0 or mm.max() > np.iinfo(np.uint16).max):
        raise GocError(
            f"depth image of frame {frame_id!r} spans [{z.min()}, {z.max()}] m; 16UC1 holds "
            "[0, 65.535] m"
        )
    png = _encode(mm.astype(np.uint16), "png", [], frame_id)
    data = DEPTH_HEADER.pack(0, 0.0, 0.0) + png
    return _compressed_message("16UC1; compressedDepth png", data, stamp_ns, frame_id)


def _encode(pixels: np.ndarray, fmt: str, params: list[int], frame_id: str) -> bytes:
    """``pixels`` compressed by OpenCV as ``fmt`` (``jpeg``/``png``).

    Raises:
        GocError: OpenCV fails to encode them.
    """
    ok, buf = cv2.imencode(".jpg" if fmt == "jpeg" else ".png", pixels, params)
    if not ok:
        raise GocError(f"OpenCV cannot encode the image of frame {frame_id!r} as {fmt}")
    return buf.tobytes()


def _compressed_message(fmt: str, data: bytes, stamp_ns: int, frame_id: str) -> Any:
    """A ``sensor_msgs/CompressedImage`` with ``format`` ``fmt`` and payload ``data``."""
    return msg.T[COMPRESSED](
        header=msg.header(stamp_ns, frame_id), format=fmt, data=np.frombuffer(data, np.uint8)
    )


# --- lens distortion --------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class CameraModel:
    """A camera's intrinsics and lens distortion, from a ``sensor_msgs/CameraInfo``.

    Equal (and hashing equally) when every field is equal, so it keys a cache of
    undistortion maps even when rebuilt from every frame's ``CameraInfo``.

    Attributes:
        k: ``K`` (3, 3) [px], read-only.
        d: Distortion coefficients ``D`` (n,), read-only; all zero or empty: none.
        model: Distortion model (``plumb_bob``, ``rational_polynomial``, ``equidistant``).
        width: Image width [px]; 0 = not stated.
        height: Image height [px]; 0 = not stated.
        frame_id: Optical frame id of the ``CameraInfo``.
    """

    k: np.ndarray
    d: np.ndarray
    model: str
    width: int
    height: int
    frame_id: str = ""

    def __post_init__(self) -> None:
        for name in ("k", "d"):
            array = np.array(getattr(self, name), np.float64)
            array.flags.writeable = False
            object.__setattr__(self, name, array)

    @property
    def distorted(self) -> bool:
        """Whether any distortion coefficient is non-zero."""
        return bool(np.any(self.d != 0.0))

    def _key(self) -> tuple[Any, ...]:
        return (
            self.k.tobytes(),
            self.d.tobytes(),
            self.model,
            self.width,
            self.height,
            self.frame_id,
        )

    def __eq__(self, other: object) -> bool:
        return isinstance(other, CameraModel) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())


def camera_model(info: Any) -> CameraModel:
    """The :class:`CameraModel` of a ``sensor_msgs/CameraInfo``.

    Args:
        info: The camera info.

    Returns:
        Its ``K``, ``D``, model and size.

    Raises:
        GocError: ``K`` not finite, ``fx`` or ``fy`` not positive, or its last row not
            ``[0, 0, 1]``; ``D`` with NaN or inf; non-zero ``D`` of an unknown model or with
            the wrong number of coefficients for its model.
    """
    frame = repr(info.header.frame_id)
    k = np.asarray(info.k, np.float64).reshape(3, 3)
    if not np.all(np.isfinite(k)) or k[0, 0] <= 0.0 or k[1, 1] <= 0.0:
        raise GocError(
            f"camera info of frame {frame}: K = {k.reshape(-1).tolist()} needs finite values "
            "and fx, fy > 0"
        )
    if not np.array_equal(k[2], [0.0, 0.0, 1.0]):
        raise GocError(
            f"camera info of frame {frame}: K's last row is {k[2].tolist()}, not [0, 0, 1]"
        )
    d = np.asarray(info.d, np.float64).reshape(-1)
    _check_distortion(d, info.distortion_model, frame)
    return CameraModel(
        k=k,
        d=d,
        model=info.distortion_model,
        width=int(info.width),
        height=int(info.height),
        frame_id=info.header.frame_id,
    )


def _check_distortion(d: np.ndarray, model: str, frame: str) -> None:
    """Check ``D`` of a ``CameraInfo`` (see :func:`camera_model`)."""
    if not np.all(np.isfinite(d)):
        raise GocError(f"camera info of frame {frame}: D = {d.tolist()} is not finite")
    if not np.any(d != 0.0):
        return
    if model not in DISTORTION_MODELS:
        raise GocError(
            f"camera info of frame {frame}: distortion model {model!r} with D = {d.tolist()}; "
            f"valid: {choices(DISTORTION_MODELS)}"
        )
    if len(d) != DISTORTION_MODELS[model]:
        raise GocError(
            f"camera info of frame {frame}: {model} needs {DISTORTION_MODELS[model]} "
            f"coefficients, D has {len(d)}"
        )


class Undistorter:
    """Remaps images of a distorted camera to the pinhole camera with the same ``K``.

    The maps are built once (``cv2.initUndistortRectifyMap``, ``cv2.fisheye`` for
    ``equidistant``); each call is two ``cv2.remap``. Colour is bilinear, depth nearest
    neighbour (never a blend of depths across an edge); pixels that map outside the image
    become black / 0 (no return).
    """

    def __init__(self, model: CameraModel, size: tuple[int, int]) -> None:
        """Build the maps.

        Args:
            model: The camera.
            size: ``(height, width)`` [px] of its images.
        """
        self.model = model
        self.size = size
        k, eye, wh = model.k, np.eye(3), (size[1], size[0])
        if model.model == "equidistant":
            self._maps = cv2.fisheye.initUndistortRectifyMap(k, model.d, eye, k, wh, cv2.CV_32FC1)
        else:
            self._maps = cv2.initUndistortRectifyMap(k, model.d, eye, k, wh, cv2.CV_32FC1)

    def __call__(
        self, rgb: np.ndarray | None, depth_m: np.ndarray | None
    ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The undistorted ``(rgb, depth_m)`` (None stays None).

        Args:
            rgb: ``(H, W, 3)`` colour, or None.
            depth_m: ``(H, W)`` depth [m] (0 = no return), or None.
        """
        out_rgb = None if rgb is None else self._remap(rgb, cv2.INTER_LINEAR)
        out_depth = None if depth_m is None else self._remap(depth_m, cv2.INTER_NEAREST)
        return out_rgb, out_depth

    def _remap(self, image: np.ndarray, interpolation: int) -> np.ndarray:
        return cv2.remap(
            image, *self._maps, interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0
        )


@functools.lru_cache(maxsize=16)
def undistorter(model: CameraModel, size: tuple[int, int]) -> Undistorter:
    """The (cached) :class:`Undistorter` of ``model`` for ``(height, width)`` [px] images."""
    return Undistorter(model, size)


def _image_size(model: CameraModel, images: list[np.ndarray]) -> tuple[int, int]:
    """The common ``(height, width)`` [px] of ``images``, checked against the camera info.

    Raises:
        GocError: Sizes that differ from each other or from a non-zero ``CameraInfo`` size.
    """
    sizes = {tuple(int(n) for n in image.shape[:2]) for image in images}
    if len(sizes) != 1:
        raise GocError(
            f"images of camera frame {model.frame_id!r} differ in size: {sorted(sizes)} "
            "(height, width)"
        )
    size = sizes.pop()
    stated = (model.height, model.width)
    if model.width and model.height and size != stated:
        raise GocError(
            f"image of camera frame {model.frame_id!r} is {size[1]}x{size[0]}, its camera "
            f"info says {model.width}x{model.height}"
        )
    return size[0], size[1]


def undistort(
    model: CameraModel, rgb: np.ndarray | None, depth_m: np.ndarray | None
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``(rgb, depth_m)`` remapped to the pinhole camera with ``model.k`` (see Undistorter).

    Args:
        model: The camera.
        rgb: ``(H, W, 3)`` colour, or None.
        depth_m: ``(H, W)`` depth [m] (0 = no return) aligned with ``rgb``, or None.

    Returns:
        The undistorted images; the very inputs (no copy) when ``model`` has no distortion.

    Raises:
        GocError: Images whose size differs from each other or from the camera info's.
    """
    images = [image for image in (rgb, depth_m) if image is not None]
    if not images:
        return rgb, depth_m
    size = _image_size(model, images)
    if not model.distorted:
        return rgb, depth_m
    return undistorter(model, size)(rgb, depth_m)


def aligned(model: CameraModel, color_msg: Any, depth_msg: Any) -> tuple[np.ndarray, np.ndarray]:
    """One camera's colour (RGB) and depth [m] decoded, undistorted and checked to align.

    Raises:
        GocError: An image that does not decode (see :func:`color`, :func:`depth`), or the two
            differ in size (depth must be aligned to colour).
    """
    rgb, depth_m = undistort(model, color(color_msg), depth(depth_msg))
    assert rgb is not None and depth_m is not None
    if rgb.shape[:2] != depth_m.shape:
        raise GocError(
            f"colour {rgb.shape[1]}x{rgb.shape[0]} and depth {depth_m.shape[1]}x"
            f"{depth_m.shape[0]} differ in size (depth must be aligned to colour)"
        )
    return rgb, depth_m

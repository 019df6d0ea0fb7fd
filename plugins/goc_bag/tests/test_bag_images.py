"""Images as ROS 2 drivers write them: raw encodings, compressed, compressedDepth, lenses.

Oracles are OpenCV's own encoders (``cv2.imencode``), headers packed here with ``struct``
and ``cv2.projectPoints``; every message goes through CDR as a bag would hold it.
"""

from __future__ import annotations

import struct
import zlib

import cv2
import numpy as np
import pytest
from goc_bag import images
from goc_bag import messages as msg

from goc_framework.errors import GocError

RNG = np.random.default_rng(7)
RGB = RNG.integers(0, 256, (6, 5, 3), dtype=np.uint8)
MM = RNG.integers(1, 9000, (6, 5)).astype(np.uint16)
K = np.array([[300.0, 0.0, 161.5], [0.0, 310.0, 118.25], [0.0, 0.0, 1.0]])
SIZE = (240, 320)  # (height, width)


def _rt(m):
    return msg.deserialize(msg.serialize(m), m.__msgtype__)


def _raw(pixels: np.ndarray, encoding: str, frame: str = "cam", pad: int = 0, **over):
    """A ``sensor_msgs/Image`` built by hand: rows of ``pixels`` bytes plus ``pad`` bytes."""
    h, w = pixels.shape[:2]
    rows = np.ascontiguousarray(pixels).view(np.uint8).reshape(h, -1)
    rows = np.hstack([rows, np.full((h, pad), 0xAB, np.uint8)])
    fields = dict(height=h, width=w, encoding=encoding, is_bigendian=0, step=rows.shape[1])
    fields |= over
    return _rt(msg.T[msg.IMAGE](header=msg.header(3, frame), data=rows.reshape(-1), **fields))


def _compressed(fmt: str, data: bytes, frame: str = "cam"):
    m = msg.T[images.COMPRESSED](
        header=msg.header(3, frame), format=fmt, data=np.frombuffer(data, np.uint8)
    )
    return _rt(m)


def _encode(pixels: np.ndarray, ext: str, *params: int) -> bytes:
    ok, buf = cv2.imencode(ext, pixels, list(params))
    assert ok
    return buf.tobytes()


# --- raw ------------------------------------------------------------------------------


def test_every_raw_colour_encoding_gives_the_same_rgb() -> None:
    alpha = RNG.integers(0, 256, (6, 5, 1), dtype=np.uint8)
    layouts = {
        "rgb8": RGB,
        "bgr8": RGB[..., ::-1],
        "rgba8": np.concatenate([RGB, alpha], axis=2),
        "bgra8": np.concatenate([RGB[..., ::-1], alpha], axis=2),
    }
    for encoding, pixels in layouts.items():
        for pad in (0, 3):  # rows padded past width * channels are fine
            got = images.color(_raw(pixels, encoding, pad=pad))
            assert got.dtype == np.uint8 and got.shape == (6, 5, 3), encoding
            np.testing.assert_array_equal(got, RGB, err_msg=encoding)
    grey = RGB[..., 1]
    np.testing.assert_array_equal(images.color(_raw(grey, "mono8")), np.dstack([grey] * 3))


def test_raw_depth_is_metres_with_no_return_as_zero() -> None:
    got = images.depth(_raw(MM, "16UC1"))
    assert got.dtype == np.float64
    np.testing.assert_array_equal(got, MM.astype(float) * 1e-3)
    big = _raw(MM.astype(">u2"), "16UC1", is_bigendian=1)
    np.testing.assert_array_equal(images.depth(big), MM.astype(float) * 1e-3)
    z = np.array([[np.nan, np.inf, -np.inf], [-0.5, 0.0, 1.25]], np.float32)
    np.testing.assert_array_equal(images.depth(_raw(z, "32FC1")), [[0, 0, 0], [0, 0, 1.25]])


# --- compressed colour ----------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["rgb8; png compressed bgr8", "bgr8; png compressed bgr8", "png"])
def test_png_colour_decodes_bit_exact(fmt: str) -> None:
    m = _compressed(fmt, _encode(RGB[..., ::-1], ".png"))
    np.testing.assert_array_equal(images.color(m), RGB)


def test_an_rgb_buffer_compressed_as_is_is_not_swapped() -> None:
    m = _compressed("rgb8; png compressed rgb8", _encode(RGB, ".png"))
    np.testing.assert_array_equal(images.color(m), RGB)


@pytest.mark.parametrize(
    "fmt", ["rgb8; jpeg compressed bgr8", "bgr8; jpeg compressed bgr8", "jpeg"]
)
def test_jpeg_colour_decodes_within_a_few_levels(fmt: str) -> None:
    v, u = np.mgrid[0:48, 0:64]
    smooth = np.dstack([u * 4, v * 5, 128 + 0 * u]).astype(np.uint8)
    got = images.color(
        _compressed(fmt, _encode(smooth[..., ::-1], ".jpg", cv2.IMWRITE_JPEG_QUALITY, 95))
    )
    err = np.abs(got.astype(int) - smooth)
    assert err.max() <= 6 and err.mean() < 1.5


def test_mono_jpeg_becomes_grey_rgb() -> None:
    _, u = np.mgrid[0:16, 0:24]
    grey = (u * 10).astype(np.uint8)
    got = images.color(_compressed("mono8; jpeg compressed mono8", _encode(grey, ".jpg")))
    assert got.shape == (16, 24, 3)
    assert np.array_equal(got[..., 0], got[..., 1]) and np.array_equal(got[..., 1], got[..., 2])
    assert np.abs(got[..., 0].astype(int) - grey).max() <= 4


def test_encoder_writes_what_image_transport_writes() -> None:
    m = _rt(images.compressed_color(RGB, 7, "cam", fmt="png"))
    assert m.format == "rgb8; png compressed bgr8" and m.header.frame_id == "cam"
    bgr = cv2.imdecode(np.asarray(m.data), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(bgr[..., ::-1], RGB)
    assert _rt(images.compressed_color(RGB, 7, "cam")).format == "rgb8; jpeg compressed bgr8"
    d = _rt(images.compressed_depth(MM * 1e-3, 7, "cam"))
    assert d.format == "16UC1; compressedDepth png"
    raw = np.asarray(d.data).tobytes()
    assert raw[:12] == struct.pack("<iff", 0, 0.0, 0.0)
    png = cv2.imdecode(np.frombuffer(raw[12:], np.uint8), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint16
    np.testing.assert_array_equal(png, MM)
    np.testing.assert_array_equal(images.depth(d), MM.astype(float) * 1e-3)


# --- compressedDepth ------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["16UC1; compressedDepth png", "16UC1; compressedDepth"])
def test_16uc1_compressed_depth_decodes_bit_exact(fmt: str) -> None:
    data = struct.pack("<iff", 0, 0.0, 0.0) + _encode(MM, ".png")
    got = images.depth(_compressed(fmt, data))
    assert got.dtype == np.float64
    np.testing.assert_array_equal(got, msg.depth(_raw(MM, "16UC1")))


def test_32fc1_compressed_depth_recovers_depth_within_its_quantisation() -> None:
    depth_max, quantisation = 10.0, 100.0  # compressed_depth_image_transport's defaults
    a = quantisation * (quantisation + 1.0)
    b = 1.0 - a / depth_max
    z = RNG.uniform(0.3, 9.9, (20, 30))
    z[0, :3] = [np.nan, 12.0, depth_max]  # no return, beyond depth_max
    with np.errstate(invalid="ignore"):
        v = np.where(z < depth_max, a / z + b, 0.0)
    v = np.nan_to_num(v).astype(np.uint16)  # C++'s float -> ushort truncates
    data = struct.pack("<iff", 0, a, b) + _encode(v, ".png")
    got = images.depth(_compressed("32FC1; compressedDepth png", data))
    np.testing.assert_array_equal(got[0, :3], 0.0)
    ok = np.isfinite(z) & (z < depth_max)
    step = z**2 / (np.float32(a) - z)  # one quantisation level at depth z
    assert np.all(np.abs(got - z)[ok] <= step[ok] * 1.001)
    assert np.abs(got - z)[ok].max() > 1e-4  # really quantised


# --- errors ---------------------------------------------------------------------------


def _png_claiming(width: int, height: int) -> bytes:
    """A real PNG whose IHDR (with a valid CRC) claims ``width x height``."""
    png = bytearray(_encode(np.zeros((4, 4), np.uint8), ".png"))
    png[16:24] = struct.pack(">II", width, height)
    png[29:33] = struct.pack(">I", zlib.crc32(bytes(png[12:29])))
    return bytes(png)


def _jpeg_claiming(width: int, height: int) -> bytes:
    jpg = bytearray(_encode(np.zeros((8, 8, 3), np.uint8), ".jpg"))
    i = jpg.find(b"\xff\xc0")
    jpg[i + 5 : i + 9] = struct.pack(">HH", height, width)
    return bytes(jpg)


RAW_BAD = [
    (
        "header 1x1, data 128x128",
        lambda: _raw(np.zeros((128, 128, 3), np.uint8), "rgb8", "cam_a", height=1, width=1, step=3),
        "color",
        r"rgb8 of frame 'cam_a'.*49152 bytes of data.*header says 1x1",
    ),
    (
        "data short",
        lambda: _raw(np.zeros((4, 4, 3), np.uint8), "rgb8", "cam_b", height=5),
        "color",
        r"rgb8 of frame 'cam_b'.*48 bytes.*4x5",
    ),
    (
        "step < row",
        lambda: _raw(np.zeros((4, 4, 3), np.uint8), "bgr8", "cam_c", step=10),
        "color",
        r"bgr8 of frame 'cam_c'.*step 10.*= 12",
    ),
    (
        "unknown colour",
        lambda: _raw(np.zeros((2, 2), np.uint16), "yuv422", "cam_d"),
        "color",
        r"frame 'cam_d'.*'yuv422'; valid: bgr8, bgra8, mono8, rgb8, rgba8",
    ),
    (
        "unknown depth",
        lambda: _raw(RGB, "rgb8", "cam_e"),
        "depth",
        r"frame 'cam_e'.*'rgb8'; valid: 16UC1, 32FC1",
    ),
    (
        "huge raw",
        lambda: _raw(
            np.zeros((1, 1), np.uint16), "16UC1", "cam_f", width=10_000, height=10_000, step=20_000
        ),
        "depth",
        r"frame 'cam_f'.*10000x10000, more than 64000000 pixels",
    ),
    (
        "empty",
        lambda: _raw(np.zeros((1, 3), np.uint16), "16UC1", "cam_g", height=0),
        "depth",
        r"frame 'cam_g'.*empty \(3x0\)",
    ),
    (
        "not an image",
        lambda: msg.camera_info(K, SIZE, 0, "cam_h"),
        "color",
        r"sensor_msgs/msg/CameraInfo; valid: sensor_msgs/msg/CompressedImage",
    ),
]

JPEG = _encode(RGB, ".jpg")
PNG = _encode(RGB, ".png")
HEADER = struct.pack("<iff", 0, 0.0, 0.0)
COMPRESSED_BAD = [
    ("garbage", "jpeg", b"\x00\x01garbage" * 10, "color", r"'cam'.*'jpeg'.*neither PNG nor JPEG"),
    (
        "truncated jpeg",
        "rgb8; jpeg compressed bgr8",
        JPEG[: len(JPEG) // 2],
        "color",
        r"'rgb8; jpeg compressed bgr8'.*jpeg payload has no image size or is truncated",
    ),
    ("truncated png", "png", PNG[:-20], "color", r"png payload has no image size or is truncated"),
    (
        "corrupt png",
        "png",
        PNG[:40] + bytes(len(PNG) - 52) + PNG[-12:],
        "color",
        r"OpenCV cannot decode",
    ),
    ("wrong codec", "jpeg", PNG, "color", r"format says jpeg but the payload is png"),
    ("other codec", "h264", JPEG, "color", r"'h264'; valid codecs: jpeg, png"),
    (
        "depth as colour",
        "16UC1; compressedDepth png",
        HEADER + PNG,
        "color",
        r"that is compressedDepth, read it with depth\(\)",
    ),
    (
        "png bomb",
        "png",
        _png_claiming(20_000, 20_000),
        "color",
        r"png payload is 20000x20000, more than 64000000 pixels",
    ),
    (
        "jpeg bomb",
        "jpeg",
        _jpeg_claiming(65_000, 65_000),
        "color",
        r"jpeg payload is 65000x65000, more than",
    ),
    ("colour as depth", "rgb8; jpeg compressed bgr8", JPEG, "depth", r"not compressedDepth"),
    (
        "short header",
        "16UC1; compressedDepth png",
        HEADER[:8],
        "depth",
        r"'16UC1; compressedDepth png'.*8 bytes, shorter than the 12-byte header",
    ),
    (
        "rvl header",
        "16UC1; compressedDepth",
        struct.pack("<iff", 1, 0, 0) + PNG,
        "depth",
        r"header compression format rvl is not supported",
    ),
    (
        "rvl format",
        "16UC1; compressedDepth rvl",
        struct.pack("<iff", 1, 0, 0),
        "depth",
        r"'rvl' compression is not supported",
    ),
    (
        "bad header",
        "16UC1; compressedDepth png",
        struct.pack("<iff", 7, 0, 0) + PNG,
        "depth",
        r"format unknown \(7\) is not supported",
    ),
    (
        "8-bit png",
        "16UC1; compressedDepth png",
        HEADER + PNG,
        "depth",
        r"PNG holds uint8 .*not one uint16 channel",
    ),
    (
        "depth encoding",
        "mono8; compressedDepth png",
        HEADER + PNG,
        "depth",
        r"encoding 'mono8'; valid: 16UC1, 32FC1",
    ),
    (
        "bad quantisation",
        "32FC1; compressedDepth png",
        struct.pack("<iff", 0, 0.0, 0.0) + _encode(MM, ".png"),
        "depth",
        r"bad depth quantisation",
    ),
    (
        "depth bomb",
        "16UC1; compressedDepth png",
        HEADER + _png_claiming(9000, 9000),
        "depth",
        r"9000x9000, more than 64000000 pixels",
    ),
]


@pytest.mark.parametrize(("case", "make", "read", "match"), RAW_BAD, ids=[c[0] for c in RAW_BAD])
def test_bad_raw_images_raise(case, make, read, match) -> None:
    with pytest.raises(GocError, match=match):
        getattr(images, read)(make())


@pytest.mark.parametrize(
    ("case", "fmt", "data", "read", "match"), COMPRESSED_BAD, ids=[c[0] for c in COMPRESSED_BAD]
)
def test_bad_compressed_images_raise(case, fmt, data, read, match) -> None:
    with pytest.raises(GocError, match=match):
        getattr(images, read)(_compressed(fmt, data))


def test_encoder_refuses_what_it_cannot_write() -> None:
    with pytest.raises(GocError, match="'webp'; valid: jpeg, png"):
        images.compressed_color(RGB, 0, "c", fmt="webp")
    with pytest.raises(GocError, match=r"frame 'c' is uint8 \(6, 5\)"):
        images.compressed_color(RGB[..., 0], 0, "c")
    with pytest.raises(GocError, match=r"16UC1 holds \[0, 65.535\] m"):
        images.compressed_depth(np.full((2, 2), 70.0), 0, "c")


# --- camera models --------------------------------------------------------------------


def _info(d, model: str, frame: str = "cam_info", k: np.ndarray = K, size=SIZE):
    info = msg.camera_info(k, size, 0, frame)
    info.d = np.asarray(d, float)
    info.distortion_model = model
    return _rt(info)


def test_camera_model_reads_k_d_and_size() -> None:
    m = images.camera_model(_info([0.1, -0.02, 0.001, 0.0, 0.003], "plumb_bob"))
    np.testing.assert_array_equal(m.k, K)
    assert m.model == "plumb_bob" and (m.width, m.height) == (320, 240) and m.distorted
    assert m.d.shape == (5,) and not m.k.flags.writeable
    assert m == images.camera_model(_info([0.1, -0.02, 0.001, 0.0, 0.003], "plumb_bob"))
    for d, model in ([], ""), (np.zeros(5), "plumb_bob"), (np.zeros(3), "mystery"):
        assert not images.camera_model(_info(d, model)).distorted


@pytest.mark.parametrize(
    ("k", "d", "model", "match"),
    [
        (np.zeros((3, 3)), np.zeros(5), "plumb_bob", r"frame 'cam_info'.*fx, fy > 0"),
        (np.where(K == 300.0, np.nan, K), np.zeros(5), "plumb_bob", r"'cam_info'.*finite"),
        (K * 2, np.zeros(5), "plumb_bob", r"'cam_info': K's last row is \[0.0, 0.0, 2.0\]"),
        (K, [0.1, np.nan, 0, 0, 0], "plumb_bob", r"'cam_info': D = .* is not finite"),
        (K, [0.1, 0, 0, 0, 0], "fov", r"model 'fov'.*valid: equidistant, plumb_bob, rational_"),
        (K, [0.1, 0, 0, 0], "plumb_bob", r"plumb_bob needs 5 coefficients, D has 4"),
    ],
)
def test_bad_camera_info_raises(k, d, model, match) -> None:
    with pytest.raises(GocError, match=match):
        images.camera_model(_info(d, model, k=k))


def _project(points: np.ndarray, model: str, d: np.ndarray) -> np.ndarray:
    """Distorted pixels (N, 2) of camera-frame points (N, 3) by OpenCV's own projection."""
    if model == "equidistant":
        uv, _ = cv2.fisheye.projectPoints(points[:, None], np.zeros(3), np.zeros(3), K, d)
    else:
        uv, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), K, d)
    return uv.reshape(-1, 2)


def _dots(uv: np.ndarray, size=SIZE, sigma: float = 1.2) -> np.ndarray:
    """An (H, W, 3) uint8 image of Gaussian dots centred at sub-pixel ``uv``."""
    v, u = np.mgrid[0 : size[0], 0 : size[1]]
    img = np.zeros(size)
    for x, y in uv:
        img += np.exp(-((u - x) ** 2 + (v - y) ** 2) / (2 * sigma**2))
    return np.dstack([np.clip(img * 255, 0, 255).astype(np.uint8)] * 3)


def _centroid(img: np.ndarray, uv: np.ndarray, r: int = 5) -> np.ndarray:
    x0, y0 = np.round(uv).astype(int)
    win = img[y0 - r : y0 + r + 1, x0 - r : x0 + r + 1, 1].astype(float)
    v, u = np.mgrid[y0 - r : y0 + r + 1, x0 - r : x0 + r + 1]
    return np.array([(u * win).sum(), (v * win).sum()]) / win.sum()


DISTORTIONS = [
    ("plumb_bob", [-0.28, 0.09, 0.0012, -0.0008, -0.012]),
    ("rational_polynomial", [0.2, 0.05, 0.0009, 0.0011, 0.01, -0.1, 0.01, 0.0]),
    ("equidistant", [0.05, -0.02, 0.004, -0.001]),
]


@pytest.mark.parametrize(("model", "d"), DISTORTIONS, ids=[m for m, _ in DISTORTIONS])
def test_undistorted_dots_land_on_their_pinhole_projection(model: str, d: list[float]) -> None:
    gx, gy = np.meshgrid(np.linspace(-0.42, 0.42, 6), np.linspace(-0.3, 0.3, 5))
    z = 1.0 + 0.5 * RNG.random(gx.size)
    points = np.column_stack([gx.ravel() * z, gy.ravel() * z, z])
    d = np.asarray(d)
    distorted = _project(points, model, d)
    pinhole = (points / points[:, 2:]) @ K.T
    assert np.abs(distorted - pinhole[:, :2]).max() > 3.0  # the lens really moves the dots
    cam = images.camera_model(_info(d, model))
    rgb, depth = images.undistort(cam, _dots(distorted), None)
    assert depth is None and rgb.dtype == np.uint8 and rgb.shape == (*SIZE, 3)
    for ref in pinhole[:, :2]:
        got = _centroid(rgb, ref)
        assert np.hypot(*(got - ref)) < 1.0, (model, ref, got)


def test_depth_is_undistorted_by_nearest_neighbour_and_outside_becomes_zero() -> None:
    model, d = DISTORTIONS[1]  # pincushion: the pinhole corners see outside the sensor
    cam = images.camera_model(_info(d, model))
    depth = RNG.uniform(0.5, 3.0, SIZE)
    depth[RNG.random(SIZE) < 0.1] = 0.0
    rgb = np.full((*SIZE, 3), 200, np.uint8)
    out_rgb, out_depth = images.undistort(cam, rgb, depth)
    assert out_depth.dtype == np.float64 and out_depth.shape == SIZE
    assert np.isin(out_depth, np.append(depth.ravel(), 0.0)).all()
    corner_ray = np.linalg.solve(K, [0.0, 0.0, 1.0])
    u, v = _project(corner_ray[None], model, np.asarray(d))[0]
    assert u < -1 or v < -1  # the corner's ray misses the image...
    assert out_depth[0, 0] == 0.0 and not out_rgb[0, 0].any()  # ...so no return and black
    assert (out_depth > 0).mean() > 0.7


def test_no_distortion_returns_the_inputs_and_maps_are_built_once() -> None:
    rgb, depth = np.zeros((*SIZE, 3), np.uint8), np.ones(SIZE)
    cam = images.camera_model(_info(np.zeros(5), "plumb_bob"))
    out = images.undistort(cam, rgb, depth)
    assert out[0] is rgb and out[1] is depth
    a = images.camera_model(_info(DISTORTIONS[0][1], "plumb_bob"))
    b = images.camera_model(_info(DISTORTIONS[0][1], "plumb_bob"))  # the next frame's info
    assert a is not b and images.undistorter(a, SIZE) is images.undistorter(b, SIZE)


def test_image_size_must_match_the_camera_info() -> None:
    cam = images.camera_model(_info(DISTORTIONS[0][1], "plumb_bob", frame="cam_s"))
    with pytest.raises(GocError, match=r"frame 'cam_s' is 300x200, its camera info says 320x240"):
        images.undistort(cam, np.zeros((200, 300, 3), np.uint8), None)
    with pytest.raises(GocError, match=r"'cam_s' differ in size"):
        images.undistort(cam, np.zeros((*SIZE, 3), np.uint8), np.zeros((200, 300)))
    unsized = images.camera_model(_info(DISTORTIONS[0][1], "plumb_bob", size=(0, 0)))
    rgb, _ = images.undistort(unsized, np.zeros((200, 300, 3), np.uint8), None)
    assert rgb.shape == (200, 300, 3)

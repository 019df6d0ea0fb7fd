"""A z-buffered numpy renderer of the kinematic world: pinhole RGB-D + segmentation cameras.

Conventions (those of ``goc_framework.perception.rgbd``): world -> camera ``p_c = R p_w + t`` with
the extrinsic ``[R | t]`` in OpenCV axes (``x`` right, ``y`` down, ``z`` forward), and pixel
``(u, v)`` (column, row) has its centre at ``K``-coordinates ``(u + 0.5, v + 0.5)``. Depth is
the camera ``z`` [m] of the nearest surface (0: no return).

Boxes (objects and grippers) are ray cast exactly: the ray of a pixel is
``p(s) = C + s D`` with ``C = -R^T t`` and ``D = R^T K^-1 (u + 0.5, v + 0.5, 1)``, so ``s``
is the depth; a box hit is the slab test in the box's frame. The table is the plane
``z = table_height`` within ``+-table_extent``. Meshes (the cloth) are rasterised triangle by
triangle in one vectorised pass: barycentric weights ``l_i`` of each pixel centre, depth
``1 / sum(l_i / z_i)`` and texture coordinates interpolated perspective-correctly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

BACKGROUND = 0
"""Segmentation id of pixels without a return."""
TABLE_ID = 1
"""Segmentation id of the table."""
TABLE_RGB = (178, 164, 140)
"""Colour of the table."""
SHADE = np.array([0.75, 0.85, 1.0])
"""Brightness of a box face whose normal is along ``x``, ``y``, ``z``."""
MAX_SPAN = 64
"""Largest triangle bounding box side [px] rasterised (larger ones are clipped)."""


@dataclass
class Camera:
    """A pinhole camera.

    Attributes:
        name: Camera name (a key of ``frames["cameras"]``).
        intrinsic: ``K`` ``(3, 3)``.
        extrinsic: ``[R | t]`` ``(3, 4)`` world -> camera (OpenCV axes).
        width: Image width [px].
        height: Image height [px].
    """

    name: str
    intrinsic: np.ndarray
    extrinsic: np.ndarray
    width: int
    height: int
    rays: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        u, v = np.meshgrid(np.arange(self.width) + 0.5, np.arange(self.height) + 0.5)
        pix = np.stack([u, v, np.ones_like(u)], axis=-1).reshape(-1, 3)
        cam = pix @ np.linalg.inv(self.intrinsic).T
        self.rays = cam @ self.extrinsic[:, :3]  # R^T K^-1 pix, one row per pixel

    @property
    def centre(self) -> np.ndarray:
        """Optical centre ``C = -R^T t`` [m]."""
        return -self.extrinsic[:, :3].T @ self.extrinsic[:, 3]

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``K``-coordinates ``(N, 2)`` and depths ``(N,)`` [m] of world points ``(N, 3)``."""
        cam = points @ self.extrinsic[:, :3].T + self.extrinsic[:, 3]
        z = cam[:, 2]
        uv = cam @ self.intrinsic.T
        return uv[:, :2] / z[:, None], z


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The extrinsic ``[R | t]`` of a camera at ``eye`` looking at ``target`` (world ``z`` up).

    Rows of ``R``: camera ``x`` (right), ``y`` (down), ``z`` (forward) in world coordinates
    (looking straight down, image ``x`` is world ``x``).
    """
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-9:  # looking straight up or down: image x along world x
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rot = np.stack([right, down, forward])
    return np.hstack([rot, (-rot @ eye)[:, None]])


def intrinsic(width: int, height: int, fov_y: float) -> np.ndarray:
    """``K`` of square pixels with vertical field of view ``fov_y`` [rad], centred."""
    f = 0.5 * height / np.tan(0.5 * fov_y)
    return np.array([[f, 0.0, 0.5 * width], [0.0, f, 0.5 * height], [0.0, 0.0, 1.0]])


@dataclass
class Box:
    """A box to ray cast: centre [m], half extents [m], rotation (box -> world), id, colour."""

    centre: np.ndarray
    half: np.ndarray
    rotation: np.ndarray
    id: int
    rgb: tuple[int, int, int]


@dataclass
class Mesh:
    """A textured triangle mesh.

    Vertices ``(N, 3)`` [m], triangles ``(T, 3)``, ``uv`` ``(N, 2)`` in ``[0, 1]``, texture
    ``(Th, Tw, 3)`` uint8, segmentation id.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    uv: np.ndarray
    texture: np.ndarray
    id: int


@dataclass
class Buffers:
    """Depth, colour and segmentation of one camera, flattened per pixel."""

    depth: np.ndarray
    rgb: np.ndarray
    seg: np.ndarray

    @classmethod
    def empty(cls, pixels: int) -> Buffers:
        """No return anywhere."""
        return cls(
            np.full(pixels, np.inf),
            np.zeros((pixels, 3), np.uint8),
            np.full(pixels, BACKGROUND, np.int32),
        )

    def write(self, idx: np.ndarray, depth: np.ndarray, rgb: np.ndarray, seg: int) -> None:
        """Keep the candidates nearer than what the buffers hold (``idx``: pixel indices)."""
        best = np.full(len(self.depth), np.inf)
        np.minimum.at(best, idx, depth)
        win = (depth <= best[idx]) & (depth < self.depth[idx])
        idx = idx[win]
        self.depth[idx] = depth[win]
        self.rgb[idx] = rgb[win]
        self.seg[idx] = seg


def render(
    camera: Camera,
    boxes: list[Box],
    meshes: list[Mesh],
    table_height: float,
    table_extent: float = 0.8,
) -> dict[str, Any]:
    """One camera's frame: ``{"rgb", "depth", "segmentation", "intrinsic", "extrinsic"}``."""
    buf = Buffers.empty(camera.width * camera.height)
    _table(camera, buf, table_height, table_extent)
    for box in boxes:
        _box(camera, buf, box)
    for mesh in meshes:
        _mesh(camera, buf, mesh)
    shape = (camera.height, camera.width)
    depth = np.where(np.isfinite(buf.depth), buf.depth, 0.0)
    return {
        "rgb": buf.rgb.reshape(*shape, 3),
        "depth": depth.reshape(shape),
        "segmentation": buf.seg.reshape(shape),
        "intrinsic": camera.intrinsic.copy(),
        "extrinsic": camera.extrinsic.copy(),
    }


def _table(camera: Camera, buf: Buffers, height: float, extent: float) -> None:
    rays, c = camera.rays, camera.centre
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (height - c[2]) / rays[:, 2]
    hit_xy = c[:2] + s[:, None] * rays[:, :2]
    hit = (s > 0) & np.all(np.abs(hit_xy) <= extent, axis=1)
    idx = np.flatnonzero(hit)
    rgb = np.broadcast_to(np.array(TABLE_RGB, np.uint8), (len(idx), 3))
    buf.write(idx, s[idx], rgb, TABLE_ID)


def _box(camera: Camera, buf: Buffers, box: Box) -> None:
    """Slab test of the pixel rays inside the box's image bounding rectangle (box frame)."""
    pixels = _footprint(camera, box)
    if not len(pixels):
        return
    origin = box.rotation.T @ (camera.centre - box.centre)
    rays = camera.rays[pixels] @ box.rotation
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-box.half - origin) / rays
        t2 = (box.half - origin) / rays
    near, far = np.minimum(t1, t2), np.maximum(t1, t2)
    near = np.where(np.isnan(near), -np.inf, near)
    far = np.where(np.isnan(far), np.inf, far)
    entry, leave = near.max(axis=1), far.min(axis=1)
    hit = (leave >= entry) & (entry > 0)
    local = np.flatnonzero(hit)
    if not len(local):
        return
    face = np.argmax(near[local], axis=1)
    normal = box.rotation[:, face].T  # the hit face's axis in the world
    shade = SHADE[np.argmax(np.abs(normal), axis=1)]
    rgb = np.clip(np.outer(shade, box.rgb), 0, 255).astype(np.uint8)
    buf.write(pixels[local], entry[local], rgb, box.id)


def _footprint(camera: Camera, box: Box) -> np.ndarray:
    """Flat indices of the pixels inside the image rectangle around ``box``'s corners."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    corners = box.centre + (signs * box.half) @ box.rotation.T
    uv, z = camera.project(corners)
    if np.any(z <= 1e-6):
        return np.arange(camera.width * camera.height)  # the camera is inside or beside it
    lo = np.clip(np.floor(uv.min(axis=0) - 0.5).astype(int), 0, [camera.width, camera.height])
    hi = np.clip(np.ceil(uv.max(axis=0) + 0.5).astype(int), 0, [camera.width, camera.height])
    cols, rows = np.arange(lo[0], hi[0]), np.arange(lo[1], hi[1])
    return (rows[:, None] * camera.width + cols[None, :]).ravel()


def _mesh(camera: Camera, buf: Buffers, mesh: Mesh) -> None:
    """Rasterise every triangle of ``mesh`` in one vectorised pass (module docstring)."""
    uv_k, z = camera.project(mesh.vertices)
    tri = mesh.triangles[np.all(z[mesh.triangles] > 1e-3, axis=1)]
    if not len(tri):
        return
    p = uv_k[tri]  # (T, 3, 2) K-coordinates of the corners
    lo = np.ceil(p.min(axis=1) - 0.5).astype(int)
    hi = np.floor(p.max(axis=1) - 0.5).astype(int)
    span = int(min(MAX_SPAN, max(1, (hi - lo).max() + 1)))
    steps = np.arange(span)
    cu = lo[:, 0, None, None] + steps[None, None, :]  # (T, 1, B) columns
    cv = lo[:, 1, None, None] + steps[None, :, None]  # (T, B, 1) rows
    cu, cv = np.broadcast_arrays(cu, cv)
    px, py = cu + 0.5, cv + 0.5
    a, b, c = p[:, 0], p[:, 1], p[:, 2]
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    ok = np.abs(area) > 1e-12
    area = np.where(ok, area, 1.0)[:, None, None]

    def edge(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        return (p1[:, 0, None, None] - p0[:, 0, None, None]) * (py - p0[:, 1, None, None]) - (
            p1[:, 1, None, None] - p0[:, 1, None, None]
        ) * (px - p0[:, 0, None, None])

    l0, l1, l2 = edge(b, c) / area, edge(c, a) / area, edge(a, b) / area
    inside = (l0 >= -1e-9) & (l1 >= -1e-9) & (l2 >= -1e-9) & ok[:, None, None]
    inside &= (cu >= 0) & (cu < camera.width) & (cv >= 0) & (cv < camera.height)
    t, r, q = np.nonzero(inside)
    if not len(t):
        return
    w = np.stack([l0[t, r, q], l1[t, r, q], l2[t, r, q]], axis=1) / z[tri[t]]
    inv = w.sum(axis=1)
    depth = 1.0 / inv
    tex_uv = np.einsum("nk,nkd->nd", w, mesh.uv[tri[t]]) / inv[:, None]
    th, tw = mesh.texture.shape[:2]
    ti = np.clip((tex_uv[:, 1] * th).astype(int), 0, th - 1)
    tj = np.clip((tex_uv[:, 0] * tw).astype(int), 0, tw - 1)
    idx = cv[t, r, q] * camera.width + cu[t, r, q]
    buf.write(idx, depth, mesh.texture[ti, tj], mesh.id)


def box_rotation(tilt: float) -> np.ndarray:
    """Rotation [box -> world] by ``tilt`` [rad] about the world ``x`` axis."""
    c, s = np.cos(tilt), np.sin(tilt)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def grid_mesh(nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """Triangles ``(2 (nx-1)(ny-1), 3)`` and ``uv`` ``(nx ny, 2)`` of an ``nx x ny`` grid."""
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    i, j = np.unravel_index(np.arange(nx * ny), (nx, ny))
    uv = np.stack([i / (nx - 1), j / (ny - 1)], axis=1)
    return tris, uv


def checker_texture(seed: int, cells: int = 8, px: int = 8) -> np.ndarray:
    """A ``(cells px, cells px, 3)`` texture of randomly coloured squares (trackable corners)."""
    rng = np.random.default_rng(seed)
    colours = rng.integers(40, 230, size=(cells, cells, 3)).astype(np.uint8)
    return np.repeat(np.repeat(colours, px, axis=0), px, axis=1)

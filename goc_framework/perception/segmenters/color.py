"""The ``color`` segmenter: objects by their colour, above the table, one blob each.

Per camera and object (its colour ``(r, g, b)`` in ``[0, 1]`` as OpenCV HSV ``(h0, s0, v0)``,
``h`` in ``[0, 180)``, ``s, v`` in ``[0, 255]``):

1. **Colour.** A chromatic colour (``s0 >= min_chroma``) keeps pixels with
   ``|h - h0| <= hue_tol`` (on the hue circle), ``s >= max(min_saturation, s0 / 3)`` and
   ``v >= min_value``: hue survives the shading of a lit scene, which mostly scales ``v``.
   An achromatic one (grey, white, black) keeps ``s <= min_chroma`` and
   ``|v - v0| <= value_tol``.
2. **Depth gate.** Pixels are back-projected with depth (:mod:`goc_framework.perception.rgbd`)
   and kept when they lie more than ``min_height`` above the table plane, fitted once per
   camera and episode by RANSAC (:func:`~goc_framework.perception.segmenters.plane.fit_plane`):
   the table, its shadows and whatever lies flat on it drop out.
3. **Morphology.** An opening with a ``kernel x kernel`` ellipse (``cv2.morphologyEx``)
   removes speckle and one-pixel bridges between blobs. (No closing: the pixels it would
   add between a cube and a gripper over it carry the gripper's depth, and one such pixel
   above the cube's top face moves its estimated centre by centimetres.)
4. **Components.** ``cv2.connectedComponentsWithStats``; components under ``min_area`` px
   are noise. The anchor is the component nearest the caller's prior (its last centre
   projected into the camera), else the largest. Components whose centroid lies within
   the object's projected diameter of the anchor's are the same object split by an
   occluder (a gripper across a face), and are kept with it.

Confidence: the kept pixels over all pixels of the colour that passed the gate (1 when the
colour makes one blob). The first frame of an episode must show every object in some
camera: otherwise the error names the object, its colour and the colours the frame holds.
"""

from __future__ import annotations

import colorsys
import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from goc_framework.errors import ConfigError
from goc_framework.interfaces.options import integer_param, real_param
from goc_framework.model.colors import PALETTE, describe_color
from goc_framework.perception.opencv import opencv
from goc_framework.perception.segmenters.base import Mask, ObjectInfo, Priors, Segmenter
from goc_framework.perception.segmenters.plane import Plane, fit_plane


def hsv_of(color: tuple[float, float, float]) -> np.ndarray:
    """``(h, s, v)`` of ``(r, g, b)`` in ``[0, 1]`` on OpenCV's 8-bit scale."""
    h, s, v = colorsys.rgb_to_hsv(*(float(c) for c in color))
    return np.array([h * 180.0, s * 255.0, v * 255.0])


def camera_points(cam: Mapping[str, Any]) -> np.ndarray:
    """World points ``(H, W, 3)`` [m] of every pixel (NaN without a depth return)."""
    depth = np.asarray(cam["depth"], float)
    k, e = np.asarray(cam["intrinsic"], float), np.asarray(cam["extrinsic"], float)
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    cam_pts = np.stack(
        [(u - k[0, 2]) * depth / k[0, 0], (v - k[1, 2]) * depth / k[1, 1], depth], axis=-1
    )
    world = (cam_pts - e[:, 3]) @ e[:, :3]
    world[depth <= 0] = np.nan
    return world


def project(point: np.ndarray, cam: Mapping[str, Any]) -> tuple[np.ndarray, float]:
    """Pixel ``(u, v)`` (column, row; centres at ``+0.5``) and depth [m] of a world point."""
    k, e = np.asarray(cam["intrinsic"], float), np.asarray(cam["extrinsic"], float)
    p = e[:, :3] @ np.asarray(point, float) + e[:, 3]
    uv = (k @ p)[:2] / p[2] - 0.5
    return uv, float(p[2])


def _mean_point(points: np.ndarray) -> np.ndarray:
    """Mean [m] of the finite rows of ``points`` ``(N, 3)`` (the origin without any)."""
    pts = points[np.all(np.isfinite(points), axis=1)]
    return pts.mean(axis=0) if len(pts) else np.zeros(3)


@dataclasses.dataclass
class CameraState:
    """What the segmenter keeps per camera for an episode: its table plane."""

    plane: Plane
    extrinsic: np.ndarray


class ColorSegmenter(Segmenter):
    """Masks from colour, a depth gate and connected components (module docstring).

    Args:
        hue_tol: Half-width of the hue band (OpenCV units, 180 per turn). 7: half the step
            from the palette's red (0) to its orange (14). Rendered bodies lie within 4 of
            their colour's hue; ManiSkill's wooden table is at 10-11, which a band of 10
            around red reached (with ``min_height=0``, for a flat target, the table then
            speckles red).
        min_saturation: Lowest saturation of a chromatic colour's pixels (0-255).
        min_value: Lowest value (brightness) of a chromatic colour's pixels (0-255).
        min_chroma: Saturation (0-255) below which a colour is achromatic.
        value_tol: Half-width of an achromatic colour's value band (0-255).
        min_height: Lowest height above the table plane of an object pixel [m].
        plane_tol: Inlier distance of the RANSAC table fit [m].
        kernel: Side of the morphology ellipse [px] (1: none).
        min_area: Fewest pixels of a component that counts.
    """

    name = "color"

    def __init__(
        self,
        hue_tol: float = 7.0,
        min_saturation: float = 60.0,
        min_value: float = 25.0,
        min_chroma: float = 50.0,
        value_tol: float = 45.0,
        min_height: float = 0.006,
        plane_tol: float = 0.004,
        kernel: int = 3,
        min_area: int = 4,
    ) -> None:
        self.hue_tol = real_param("hue_tol", hue_tol, low=0.0, high=90.0)
        self.min_saturation = real_param("min_saturation", min_saturation, low=0.0, high=255.0)
        self.min_value = real_param("min_value", min_value, low=0.0, high=255.0)
        self.min_chroma = real_param("min_chroma", min_chroma, low=0.0, high=255.0)
        self.value_tol = real_param("value_tol", value_tol, low=0.0, high=255.0)
        self.min_height = real_param("min_height", min_height, low=0.0)
        self.plane_tol = real_param("plane_tol", plane_tol, low=0.0, strict=True)
        self.kernel = integer_param("kernel", kernel)
        self.min_area = integer_param("min_area", min_area)
        self.cameras: dict[str, CameraState] = {}
        self.first = True

    def reset(self, objects: Mapping[str, ObjectInfo]) -> None:
        """Forget the table planes; the next frame is an episode's first."""
        self.cameras, self.first = {}, True

    # -- pixels ------------------------------------------------------------------------------
    def colour_mask(self, hsv: np.ndarray, color: tuple[float, float, float]) -> np.ndarray:
        """``(H, W)`` bool: the pixels of ``hsv`` (OpenCV 8-bit HSV) that have ``color``."""
        h0, s0, v0 = hsv_of(color)
        h, s, v = (hsv[..., i].astype(float) for i in range(3))
        if s0 < self.min_chroma:
            return (s <= self.min_chroma) & (np.abs(v - v0) <= self.value_tol)
        dh = np.abs(h - h0)
        dh = np.minimum(dh, 180.0 - dh)
        sat = max(self.min_saturation, s0 / 3.0)
        return (dh <= self.hue_tol) & (s >= sat) & (v >= self.min_value)

    def plane(self, name: str, cam: Mapping[str, Any], points: np.ndarray) -> Plane:
        """The table plane of camera ``name`` (fitted on its first frame, or when it moved)."""
        ext = np.asarray(cam["extrinsic"], float)
        state = self.cameras.get(name)
        if state is None or not np.allclose(state.extrinsic, ext, atol=1e-6):
            flat = points.reshape(-1, 3)
            state = CameraState(fit_plane(flat, self.plane_tol), ext.copy())
            self.cameras[name] = state
        return state.plane

    def gate(self, name: str, cam: Mapping[str, Any], points: np.ndarray) -> np.ndarray:
        """``(H, W)`` bool: pixels (world ``points`` [m]) over ``min_height`` above the table."""
        plane = self.plane(name, cam, points)
        with np.errstate(invalid="ignore"):
            return plane.height(points) > self.min_height

    def clean(self, mask: np.ndarray) -> np.ndarray:
        """Opening of ``mask`` with a ``kernel`` ellipse."""
        if self.kernel <= 1:
            return mask
        cv2 = opencv("perception.segmenter=color")
        element = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (self.kernel, self.kernel))
        img = mask.astype(np.uint8)
        return cv2.morphologyEx(img, cv2.MORPH_OPEN, element).astype(bool)

    # -- components --------------------------------------------------------------------------
    def pick(
        self,
        mask: np.ndarray,
        cam: Mapping[str, Any],
        points: np.ndarray,
        info: ObjectInfo,
        prior: np.ndarray | None,
    ) -> Mask:
        """The object's blob(s) of ``mask`` (module docstring, step 4; ``points`` [m])."""
        cv2 = opencv("perception.segmenter=color")
        _, labels, stats, centroids = cv2.connectedComponentsWithStats(
            mask.astype(np.uint8), connectivity=8
        )
        areas = stats[1:, cv2.CC_STAT_AREA]
        good = np.flatnonzero(areas >= self.min_area) + 1
        if not len(good):
            return Mask(np.zeros_like(mask, bool), 0.0)
        radius = np.inf
        anchor = int(good[np.argmax(stats[good, cv2.CC_STAT_AREA])])
        if prior is not None and np.all(np.isfinite(prior)):
            uv, depth = project(prior, cam)
            if depth > 0:
                anchor = int(good[np.argmin(np.linalg.norm(centroids[good] - uv, axis=1))])
        if info.half is not None:
            uv, depth = project(_mean_point(points[labels == anchor]), cam)
            focal = float(np.asarray(cam["intrinsic"], float)[0, 0])
            radius = 2.0 * float(np.linalg.norm(info.half)) * focal / max(depth, 1e-3)
        near = np.linalg.norm(centroids[good] - centroids[anchor], axis=1) <= radius
        keep = np.isin(labels, good[near])
        total = int(areas[good - 1].sum())
        return Mask(keep, float(keep.sum()) / max(total, 1))

    # -- the interface -----------------------------------------------------------------------
    def segment(
        self,
        frames: Mapping[str, Any],
        objects: Mapping[str, ObjectInfo],
        priors: Priors | None = None,
    ) -> dict[str, dict[str, Mask]]:
        """Masks by colour of every object in every camera (module docstring).

        Raises:
            ConfigError: An object without a colour, or (first frame) one whose colour
                no camera shows.
        """
        cv2 = opencv("perception.segmenter=color")
        missing = sorted(n for n, o in objects.items() if o.color is None)
        if missing:
            raise ConfigError(
                f"perception.segmenter=color: no colour for object(s) {missing}; give them "
                "in the task file (scene.objects.NAME.color) or as perception.colors="
                f"{{{missing[0]}: red}} (palette: {', '.join(sorted(PALETTE))}, or [r, g, b])"
            )
        out: dict[str, dict[str, Mask]] = {}
        gated: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for cam_name, cam in frames["cameras"].items():
            hsv = cv2.cvtColor(np.ascontiguousarray(cam["rgb"], np.uint8), cv2.COLOR_RGB2HSV)
            points = camera_points(cam)
            above = self.gate(cam_name, cam, points)
            gated[cam_name] = (hsv, above)
            masks = {}
            for name, info in objects.items():
                assert info.color is not None
                raw = self.clean(self.colour_mask(hsv, info.color) & above)
                prior = None if priors is None else priors.get(name)
                masks[name] = self.pick(raw, cam, points, info, prior)
            out[cam_name] = masks
        if self.first:
            self._check_first(out, objects, gated)
            self.first = False
        return out

    def _check_first(
        self,
        out: Mapping[str, Mapping[str, Mask]],
        objects: Mapping[str, ObjectInfo],
        gated: Mapping[str, tuple[np.ndarray, np.ndarray]],
    ) -> None:
        """Every object is seen in some camera of the first frame (else a clear error)."""
        for name, info in objects.items():
            if any(masks[name].pixels.any() for masks in out.values()):
                continue
            assert info.color is not None
            raise ConfigError(
                f"perception.segmenter=color: object {name!r}, colour "
                f"{describe_color(info.color)}, matches nothing in the first frame; the "
                f"frame holds above the table: {self.holdings(gated)}"
            )

    def holdings(self, gated: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> str:
        """What the gated, cleaned pixels of every camera show, by palette colour (``red 4 px``)."""
        counts = {}
        for name, rgb in PALETTE.items():
            counts[name] = sum(
                int(self.clean(self.colour_mask(hsv, rgb) & above).sum())
                for hsv, above in gated.values()
            )
        shown = [f"{n} {c} px" for n, c in sorted(counts.items(), key=lambda x: -x[1]) if c]
        total = sum(int(above.sum()) for _, above in gated.values())
        return (", ".join(shown) if shown else "no palette colour") + f" (of {total} px)"

"""Camera frames in a recording: the pinhole, colour, depth, masks and projected keypoints.

Frames follow the framework's convention (``frames["cameras"][NAME]`` with ``rgb``,
``depth`` [m], ``segmentation``, ``intrinsic`` ``K`` and ``extrinsic`` ``[R | t]`` world ->
camera in OpenCV axes). Rerun's pinhole uses the same axes (right, down, forward) and puts
pixel centres at ``+0.5``, as ``K`` does here.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import rerun as rr


def camera_pose(extrinsic: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera -> world rotation ``R^T`` and translation ``-R^T t`` of ``[R | t]``."""
    ext = np.asarray(extrinsic, float)
    rot = ext[:, :3]
    return rot.T, -rot.T @ ext[:, 3]


def project(points: np.ndarray, intrinsic: np.ndarray, extrinsic: np.ndarray) -> np.ndarray:
    """Pixel coordinates ``(N, 2)`` of world points ``(N, 3)``; NaN rows behind the camera."""
    ext = np.asarray(extrinsic, float)
    cam = np.asarray(points, float).reshape(-1, 3) @ ext[:, :3].T + ext[:, 3]
    uv = cam @ np.asarray(intrinsic, float).T
    with np.errstate(divide="ignore", invalid="ignore"):
        out = uv[:, :2] / uv[:, 2:3]
    out[cam[:, 2] <= 1e-6] = np.nan
    return out


def log_cameras(
    rec: rr.RecordingStream,
    frames: Mapping[str, Any],
    estimates: Mapping[str, np.ndarray],
    images: bool,
) -> None:
    """Log every camera's pose, and with ``images`` its images and the projected estimates.

    Args:
        rec: The recording.
        frames: The observation's frames.
        estimates: Keypoint name -> the planner's estimate [m].
        images: Whether this cycle logs images (they cost most of a recording).
    """
    for name, cam in (frames.get("cameras") or {}).items():
        if not isinstance(cam, Mapping) or "intrinsic" not in cam or "extrinsic" not in cam:
            continue
        path = f"cameras/{name}"
        rot, trans = camera_pose(cam["extrinsic"])
        height, width = _shape(cam)
        rec.log(path, rr.Transform3D(translation=trans, mat3x3=rot))
        rec.log(
            path,
            rr.Pinhole(
                image_from_camera=np.asarray(cam["intrinsic"], float),
                resolution=[width, height],
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=0.1,
            ),
        )
        if not images:
            continue
        if "rgb" in cam:
            rec.log(f"{path}/rgb", rr.Image(np.asarray(cam["rgb"], np.uint8)))
        if "depth" in cam:
            rec.log(f"{path}/depth", rr.DepthImage(np.asarray(cam["depth"], np.float32), meter=1.0))
        if "segmentation" in cam:
            seg = np.asarray(cam["segmentation"])
            rec.log(f"{path}/segmentation", rr.SegmentationImage(seg.astype(np.uint16)))
        names = list(estimates)
        if names:
            pts = np.asarray([estimates[k] for k in names], float).reshape(-1, 3)
            uv = project(pts, cam["intrinsic"], cam["extrinsic"])
            keep = np.isfinite(uv).all(axis=1)
            rec.log(
                f"{path}/keypoints",
                rr.Points2D(uv[keep], labels=[n for n, k in zip(names, keep, strict=True) if k]),
            )


def _shape(cam: Mapping[str, Any]) -> tuple[int, int]:
    """``(height, width)`` of a camera's images [px]."""
    for key in ("rgb", "depth", "segmentation"):
        if key in cam:
            shape = np.shape(cam[key])
            return int(shape[0]), int(shape[1])
    k = np.asarray(cam["intrinsic"], float)
    return int(np.rint(2 * k[1, 2])), int(np.rint(2 * k[0, 2]))

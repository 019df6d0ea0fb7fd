"""The ``realsense`` recording profile: a bag as a real robot's RGB-D camera would leave it.

``goc record record.profile=realsense`` writes only what such a robot has: per camera
``{camera}/color/image_raw`` (rgb8), ``{camera}/aligned_depth_to_color/image_raw`` (16UC1
[mm]) and ``{camera}/color/camera_info``, the cameras on ``/tf_static``, ``/joint_states``
and ``/tf``; no segmentation, no true keypoints, no scene metadata, no decisions. The
images carry a RealSense D4xx's artefacts, drawn from a generator seeded by the run's seed:

- depth noise growing with range, ``sigma(z) = depth_noise (z / 1 m)^2`` (stereo depth
  error grows with the square of the distance);
- holes at edges: a pixel whose depth differs from a 4-neighbour's by more than
  ``edge_jump`` loses its return with probability ``edge_holes``, and any pixel with
  probability ``dropout`` (invalid stereo matches);
- 1 mm quantisation (16UC1);
- RGB noise: Gaussian of ``rgb_noise`` levels per channel, clipped to ``[0, 255]``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from goc_framework.errors import ConfigError

PROFILES = ("goc", "realsense")
"""``record.profile``: everything this project knows (``goc``), or a real camera's topics."""


@dataclasses.dataclass(frozen=True)
class RealsenseNoise:
    """The artefacts of the ``realsense`` profile (module docstring).

    Attributes:
        depth_noise: ``sigma`` of the depth noise at 1 m [m].
        edge_jump: Depth step between neighbours that makes an edge [m].
        edge_holes: Probability that an edge pixel has no return.
        dropout: Probability that any pixel has no return.
        rgb_noise: Standard deviation of the colour noise [8-bit levels].
    """

    depth_noise: float = 0.001
    edge_jump: float = 0.01
    edge_holes: float = 0.5
    dropout: float = 0.002
    rgb_noise: float = 2.0

    @classmethod
    def from_config(cls, data: dict[str, Any] | None) -> RealsenseNoise:
        """The artefacts from ``record.realsense`` (missing keys keep their defaults).

        Raises:
            ConfigError: An unknown key or a negative value (probabilities above 1).
        """
        data = dict(data or {})
        valid = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(data) - set(valid))
        if unknown:
            raise ConfigError(f"record.realsense: unknown key(s) {unknown}; valid: {valid}")
        made = cls(**{k: float(v) for k, v in data.items()})
        for key in valid:
            value = getattr(made, key)
            high = 1.0 if key in ("edge_holes", "dropout") else np.inf
            if not 0.0 <= value <= high:
                raise ConfigError(f"record.realsense.{key}={value!r} must lie in [0, {high:g}]")
        return made

    def depth(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A noisy, holed, mm-quantised copy of ``depth`` [m] (0: no return)."""
        d = np.asarray(depth, float)
        valid = d > 0
        noisy = d + rng.normal(0.0, 1.0, d.shape) * self.depth_noise * d**2
        holes = rng.random(d.shape) < self.dropout
        edges = edge_pixels(d, self.edge_jump)
        holes |= edges & (rng.random(d.shape) < self.edge_holes)
        out = np.where(valid & ~holes, np.round(np.maximum(noisy, 0.0) * 1000.0) / 1000.0, 0.0)
        return out

    def rgb(self, rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """``rgb`` (uint8) with Gaussian noise of ``rgb_noise`` levels, clipped."""
        noisy = np.asarray(rgb, float) + rng.normal(0.0, self.rgb_noise, np.shape(rgb))
        return np.clip(np.round(noisy), 0, 255).astype(np.uint8)


def edge_pixels(depth: np.ndarray, jump: float) -> np.ndarray:
    """``(H, W)`` bool: pixels whose depth differs from a 4-neighbour's by more than ``jump``.

    A pixel without a return next to one with a return is an edge too.
    """
    d = np.asarray(depth, float)
    out = np.zeros(d.shape, bool)
    dy = np.abs(np.diff(d, axis=0)) > jump
    dx = np.abs(np.diff(d, axis=1)) > jump
    out[1:] |= dy
    out[:-1] |= dy
    out[:, 1:] |= dx
    out[:, :-1] |= dx
    return out


def check_profile(profile: str) -> str:
    """``profile`` when it is one of :data:`PROFILES`.

    Raises:
        ConfigError: Another name (the message lists the valid ones).
    """
    if profile not in PROFILES:
        raise ConfigError(f"record.profile={profile!r}; valid: {', '.join(PROFILES)}")
    return profile

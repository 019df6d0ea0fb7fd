"""The segmenter interface: camera frames in, one mask and a confidence per object out.

A segmenter tells ``perception=rgbd`` (and ``klt``, for the objects it does not track) which
pixels of each camera belong to which object; depth and the camera models then give the
keypoints. It is a plugin of the ``goc_framework.segmenters`` entry-point group, selected
with ``perception.segmenter=NAME`` and configured with ``perception.segmenter_params``.

A call sees one frame of every camera (``frames["cameras"][NAME]``: ``rgb`` ``(H, W, 3)``
uint8, ``depth`` ``(H, W)`` [m] (0: no return), ``intrinsic`` ``K``, ``extrinsic``
``[R | t]`` world -> camera, and ``segmentation`` where the world has one) and the objects
to find (:class:`ObjectInfo`); it returns, per camera and object, a :class:`Mask`. An object
a camera does not see is left out of that camera's answer (or given an empty mask).
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any

import numpy as np


@dataclasses.dataclass(frozen=True)
class ObjectInfo:
    """What a segmenter may know of one object.

    Attributes:
        name: The object's name (``scene.objects`` or the world's actor name).
        id: Its id in the world's segmentation image, or ``None`` (a real camera).
        half: Half extents ``h`` ``(3,)`` [m], or ``None``.
        color: ``(r, g, b)`` in ``[0, 1]``, or ``None`` (unknown).
    """

    name: str
    id: int | None = None
    half: np.ndarray | None = None
    color: tuple[float, float, float] | None = None


@dataclasses.dataclass(frozen=True)
class Mask:
    """One object's pixels in one camera.

    Attributes:
        pixels: ``(H, W)`` bool, the object's pixels.
        confidence: How sure the segmenter is that these pixels are the object, in
            ``[0, 1]``.
    """

    pixels: np.ndarray
    confidence: float = 1.0


Priors = Mapping[str, np.ndarray]
"""Object name -> its last estimated centre [m] (what the caller believes)."""


class Segmenter(ABC):
    """Masks of known objects in RGB-D frames (see the module docstring).

    A subclass sets :attr:`name`, may override :meth:`reset` (a new episode: forget any
    tracking state) and implements :meth:`segment`. Its constructor's keyword arguments are
    its parameters (``perception.segmenter_params``).
    """

    name: str = ""
    needs_ids: bool = False
    """Whether it reads the world's segmentation ids (:attr:`ObjectInfo.id`)."""

    def reset(self, objects: Mapping[str, ObjectInfo]) -> None:  # noqa: B027 - optional hook
        """Start an episode with these objects to find."""

    @abstractmethod
    def segment(
        self,
        frames: Mapping[str, Any],
        objects: Mapping[str, ObjectInfo],
        priors: Priors | None = None,
    ) -> dict[str, dict[str, Mask]]:
        """Camera name -> object name -> mask, for one frame of every camera.

        Args:
            frames: The observation's frames (``{"cameras": {NAME: {...}}, ...}``).
            objects: The objects to find.
            priors: The caller's last estimate of each object's centre [m] (a segmenter
                may prefer the pixels consistent with it).
        """

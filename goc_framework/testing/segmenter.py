"""The segmenter suite: a segmenter on the synthetic scene of :mod:`goc_framework.testing.scene`.

A segmenter that reads the world's ids (``needs_ids``) gets frames with segmentation images
and objects with ids; any other gets neither (a real camera). Checks:

- it is a ``Segmenter`` with its registered ``name`` and a boolean ``needs_ids``;
- after ``reset`` it answers for exactly the frame's cameras, each mask ``(H, W)`` bool with
  a confidence in ``[0, 1]``;
- every object (all are in full view of both cameras) is found with an IoU of at least
  ``min_iou`` against the renderer's mask, with confidence ``>= min_confidence``;
- priors at the true centres keep it so;
- the same frame twice gives the same masks.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from goc_framework.perception.segmenters.base import Mask, Segmenter
from goc_framework.testing import scene
from goc_framework.testing.backends import Backend, resolve
from goc_framework.testing.suites import suite_class


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (0 when both are empty)."""
    return float((a & b).sum()) / max(int((a | b).sum()), 1)


def segment(
    segmenter: Segmenter, priors: dict[str, np.ndarray] | None = None
) -> dict[str, dict[str, Mask]]:
    """Reset ``segmenter`` on the scene's objects and segment one frame of both cameras."""
    infos = scene.object_infos(with_ids=segmenter.needs_ids)
    segmenter.reset(infos)
    return segmenter.segment(scene.frames(with_segmentation=segmenter.needs_ids), infos, priors)


class SegmenterChecks:
    """The checks; :func:`segmenter_suite` binds them to segmenters (a ``backend`` argument)."""

    min_iou: float = 0.75
    min_confidence: float = 0.9

    @pytest.fixture
    def segmenter(self, backend: Backend) -> Segmenter:
        """A fresh instance of the segmenter."""
        made = backend.make()
        assert isinstance(made, Segmenter), f"{backend.name} is not a Segmenter"
        return made

    def test_is_a_segmenter_named_like_its_entry_point(
        self, segmenter: Segmenter, backend: Backend
    ) -> None:
        """A ``Segmenter`` with a boolean ``needs_ids`` and its registered ``name``."""
        assert isinstance(segmenter.needs_ids, bool)
        if backend.entry is not None:
            assert segmenter.name == backend.entry

    def test_masks_are_well_formed(self, segmenter: Segmenter) -> None:
        """The frame's cameras; ``(H, W)`` bool masks with confidences in ``[0, 1]``."""
        out = segment(segmenter)
        assert set(out) == set(scene.CAMERAS)
        w, h = scene.SIZE
        for cam, masks in out.items():
            assert set(masks) <= {b.name for b in scene.BOXES}, cam
            for name, mask in masks.items():
                pixels = np.asarray(mask.pixels)
                assert pixels.shape == (h, w) and pixels.dtype == bool, (cam, name)
                assert 0.0 <= mask.confidence <= 1.0, (cam, name, mask.confidence)

    @pytest.mark.parametrize("with_priors", [False, True], ids=["no-priors", "priors"])
    def test_every_object_is_found(self, segmenter: Segmenter, with_priors: bool) -> None:
        """Every object in both cameras: IoU >= ``min_iou``, confident."""
        priors = scene.truth() if with_priors else None
        out = segment(segmenter, priors)
        for cam, truth in scene.truth_masks().items():
            for name, want in truth.items():
                mask = out[cam].get(name)
                assert mask is not None, f"{name} not found in camera {cam}"
                overlap = iou(np.asarray(mask.pixels), want)
                assert overlap >= self.min_iou, (cam, name, overlap)
                assert mask.confidence >= self.min_confidence, (cam, name, mask.confidence)

    def test_the_same_frame_gives_the_same_masks(self, segmenter: Segmenter) -> None:
        """Segmenting the same frame twice (reset between) gives identical masks."""
        one, two = segment(segmenter), segment(segmenter)
        for cam, masks in one.items():
            assert set(masks) == set(two[cam])
            for name, mask in masks.items():
                np.testing.assert_array_equal(mask.pixels, two[cam][name].pixels)
                assert mask.confidence == two[cam][name].confidence


def segmenter_suite(
    *names: str | Backend,
    factory: Callable[[], Segmenter] | None = None,
    min_iou: float = 0.75,
    min_confidence: float = 0.9,
    **params: Any,
) -> type:
    """The segmenter suite as a pytest class, for registered segmenters or a factory.

    ``TestColor = segmenter_suite("color")``; ``segmenter_suite(factory=MySegmenter)``.

    Args:
        *names: Registered names (``goc_framework.segmenters``) or ready backends.
        factory: Builds the segmenter under test.
        min_iou: Smallest IoU of a mask with the true one.
        min_confidence: Smallest confidence of a mask of an object in full view.
        **params: Constructor keywords of the one registered segmenter.

    Returns:
        A class to bind to a ``Test*`` name in a test module.
    """
    backends = resolve("segmenter", names, factory, params)
    cls = suite_class("SegmenterSuite", (SegmenterChecks,), backends)
    cls.min_iou = float(min_iou)  # type: ignore[attr-defined]
    cls.min_confidence = float(min_confidence)  # type: ignore[attr-defined]
    return cls

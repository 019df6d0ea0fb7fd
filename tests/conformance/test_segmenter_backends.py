"""Every installed segmenter through the framework's segmenter suite (synthetic frames)."""

from __future__ import annotations

from goc_framework.testing import installed, segmenter_suite

TestSegmenters = segmenter_suite(*installed("segmenter"))


def test_builtin_segmenters_are_registered() -> None:
    assert {"sim", "color"} <= set(installed("segmenter"))

"""The built-in perception sources through the framework's perception suite.

``ground_truth``, ``degraded`` (its defaults: no noise, latency or dropout), ``rgbd`` (with
the ``sim`` and the ``color`` segmenter) and ``klt`` (its boxes through its segmentation
source) on the suite's synthetic scene. ``replay`` (goc-bag) needs a recording and is
tested beside its plugin.
"""

from __future__ import annotations

from goc_framework.testing import perception_suite, registered

TestPerceptionSources = perception_suite(
    "ground_truth",
    "degraded",
    "rgbd",
    registered("perception", "rgbd", id="rgbd-color", segmenter="color"),
    "klt",
)

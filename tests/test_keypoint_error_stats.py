"""``metrics.json``'s keypoint error statistics (``perception.keypoint_error_*``)."""

from __future__ import annotations

import numpy as np
import pytest

from goc_framework.perception.keypoint_errors import keypoint_error_stats


def test_mean_p95_max_and_the_fraction_of_frames_each_keypoint_is_seen() -> None:
    errors = [{"a": 0.001, "b": 0.004}, {"a": 0.003}, {}, {"a": 0.002, "b": 0.010}]
    out = keypoint_error_stats(errors)
    every = [0.001, 0.004, 0.003, 0.002, 0.010]
    assert out["keypoint_error_mean_m"] == pytest.approx(np.mean(every))
    assert out["keypoint_error_p95_m"] == pytest.approx(np.percentile(every, 95))
    assert out["keypoint_error_max_m"] == pytest.approx(0.010)
    assert out["keypoint_error_per_cycle_m"] == pytest.approx([0.0025, 0.003, None, 0.006])
    assert out["observed_fraction"] == {"a": 0.75, "b": 0.5}
    b = out["keypoint_error_by_keypoint"]["b"]
    assert (b["mean_m"], b["max_m"], b["observed_fraction"]) == pytest.approx((0.007, 0.01, 0.5))
    assert b["p95_m"] == pytest.approx(0.004 + 0.95 * 0.006)


def test_no_estimates_give_none_not_nan() -> None:
    out = keypoint_error_stats([{}, {}])
    assert out["keypoint_error_mean_m"] is None and out["keypoint_error_max_m"] is None
    assert out["observed_fraction"] == {} and out["keypoint_error_per_cycle_m"] == [None, None]

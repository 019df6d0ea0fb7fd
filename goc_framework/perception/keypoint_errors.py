"""A perception source's keypoint errors against the world's truth, summarised.

The statistics ``metrics.json`` carries under ``perception`` (``keypoint_error_*``, see
``docs/perception.md``); the ``rgbd`` and ``klt`` sources report them from
:meth:`~goc_framework.interfaces.perception.Perception.summary`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


def keypoint_error_stats(errors: Sequence[dict[str, float]]) -> dict[str, Any]:
    """Keypoint errors of a perception source against the world's truth, summarised.

    Args:
        errors: One mapping per perceived frame: keypoint -> ``|p_est - p_true|`` [m] of
            each keypoint estimated (and with a truth) that frame.

    Returns:
        ``keypoint_error_mean_m``, ``keypoint_error_p95_m``, ``keypoint_error_max_m`` over
        every estimate (``None`` without any), ``keypoint_error_per_cycle_m`` (the mean of
        each frame, ``None`` where none), ``observed_fraction`` (keypoint -> share of the
        frames it was estimated in) and ``keypoint_error_by_keypoint`` (keypoint ->
        ``{mean_m, p95_m, max_m, observed_fraction}``).
    """
    values = np.array([v for e in errors for v in e.values()], float)
    keys = sorted({k for e in errors for k in e})
    frames = max(len(errors), 1)
    by_key: dict[str, dict[str, float]] = {}
    for k in keys:
        own = np.array([e[k] for e in errors if k in e], float)
        by_key[k] = {
            "mean_m": float(own.mean()),
            "p95_m": float(np.percentile(own, 95)),
            "max_m": float(own.max()),
            "observed_fraction": len(own) / frames,
        }
    have = bool(values.size)
    return {
        "keypoint_error_mean_m": float(values.mean()) if have else None,
        "keypoint_error_p95_m": float(np.percentile(values, 95)) if have else None,
        "keypoint_error_max_m": float(values.max()) if have else None,
        "keypoint_error_per_cycle_m": [
            float(np.mean(list(e.values()))) if e else None for e in errors
        ],
        "observed_fraction": {k: v["observed_fraction"] for k, v in by_key.items()},
        "keypoint_error_by_keypoint": by_key,
    }

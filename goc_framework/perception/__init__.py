"""The built-in perception sources: ground truth, degraded, ``rgbd`` and ``klt``.

In 0.1.0 ``goc_framework.perception`` was a module; its names still resolve here through
0.2.x with a ``DeprecationWarning`` (:data:`goc_framework.deprecated.PERCEPTION_0_1`).
"""

from __future__ import annotations

import importlib
from typing import Any


def __getattr__(name: str) -> Any:
    from goc_framework import deprecated

    home = deprecated.PERCEPTION_0_1.get(name)
    if home is None:
        raise AttributeError(f"module 'goc_framework.perception' has no attribute {name!r}")
    deprecated.warn(
        f"goc_framework.perception.{name} moved in goc-framework 0.2.0 and this alias goes in "
        f"{deprecated.REMOVED_IN}: import {name} from "
        + ("goc_framework.api (the plugin API)" if name == "Perception" else home),
        skip=1,
    )
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value

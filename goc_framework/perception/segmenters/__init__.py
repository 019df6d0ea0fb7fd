"""Segmenters: which pixels of each camera are which object (``perception.segmenter=NAME``).

The interface is :class:`~goc_framework.perception.segmenters.base.Segmenter`; built in are
``sim`` (the world's segmentation image) and ``color`` (colour, depth gate, components).
:func:`create_segmenter` builds a registered one by name.
"""

from __future__ import annotations

from typing import Any

from goc_framework import registry
from goc_framework.errors import ConfigError, ParameterError, PluginError, choices
from goc_framework.perception.segmenters.base import Mask, ObjectInfo, Segmenter

__all__ = ["Mask", "ObjectInfo", "Segmenter", "create_segmenter", "segmenter_names"]


def segmenter_names() -> list[str]:
    """The registered segmenters (``goc_framework.segmenters`` entry points), sorted."""
    return sorted(registry.available("segmenter"))


def create_segmenter(name: Any, params: dict[str, Any] | None = None) -> Segmenter:
    """The registered segmenter ``name`` built with ``params``.

    Raises:
        ParameterError: ``name`` is not a registered segmenter (the message lists them),
            fails to load, or refuses its parameters (named ``segmenter_params.KEY``).
    """
    valid = segmenter_names()
    if not isinstance(name, str) or name not in valid:
        raise ParameterError("segmenter", f"={name!r} is not a segmenter; valid: {choices(valid)}")
    try:
        made = registry.create("segmenter", name, **dict(params or {}))
    except ParameterError as exc:
        raise exc.under("segmenter_params") from None
    except (PluginError, ConfigError) as exc:
        raise ParameterError("segmenter_params", f" of {name!r}: {exc}") from None
    if not isinstance(made, Segmenter):
        raise ParameterError("segmenter", f"={name!r} is a {type(made).__name__}, not a Segmenter")
    return made

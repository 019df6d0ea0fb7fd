"""OpenCV, imported where a perception source or segmenter first needs it."""

from __future__ import annotations

from typing import Any

from goc_framework.errors import GocError


def opencv(needed_by: str) -> Any:
    """The ``cv2`` module.

    Args:
        needed_by: What needs it, as a user selects it (``perception=klt``), for the message.

    Raises:
        GocError: OpenCV is not installed (the message gives the install command).
    """
    try:
        import cv2
    except ImportError as exc:  # pragma: no cover - opencv ships with the default set-up
        raise GocError(
            f"{needed_by} needs OpenCV: pip install 'goc-framework[klt]' (opencv-python)"
        ) from exc
    return cv2

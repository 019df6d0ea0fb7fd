"""The ``sim`` segmenter: the world's own segmentation image (``segmentation == id``)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from goc_framework.errors import GocError
from goc_framework.perception.segmenters.base import Mask, ObjectInfo, Priors, Segmenter


class SimSegmenter(Segmenter):
    """Each object's pixels are those of its id in the camera's ``segmentation`` image.

    Confidence 1 for every mask: the simulator knows.
    """

    name = "sim"
    needs_ids = True

    def segment(
        self,
        frames: Mapping[str, Any],
        objects: Mapping[str, ObjectInfo],
        priors: Priors | None = None,
    ) -> dict[str, dict[str, Mask]]:
        """Masks from the segmentation image of every camera.

        Raises:
            GocError: A camera has no segmentation image, or an object has no id (the
                message names them and points to ``segmenter=color``).
        """
        out: dict[str, dict[str, Mask]] = {}
        for cam_name, cam in frames["cameras"].items():
            if cam.get("segmentation") is None:
                raise GocError(
                    f"perception.segmenter=sim needs segmentation images; camera {cam_name!r} "
                    "has none (a real camera): use perception.segmenter=color"
                )
            seg = np.asarray(cam["segmentation"])
            masks = {}
            for name, info in objects.items():
                if info.id is None:
                    raise GocError(
                        f"perception.segmenter=sim: object {name!r} has no segmentation id; "
                        "use perception.segmenter=color"
                    )
                masks[name] = Mask(seg == int(info.id), 1.0)
            out[cam_name] = masks
        return out

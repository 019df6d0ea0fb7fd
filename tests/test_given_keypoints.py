"""perception=rgbd passes through the keypoints of objects the world gives (frames["given"]).

A goal marker ManiSkill hides from the cameras has no pixels to segment; its position is part
of the task the env states, and the world hands it over as ``frames["given"][OBJECT]``.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from goc_framework.errors import GocError
from goc_framework.perception.rgbd import RgbdPerception
from goc_framework.testing import scene


def _hidden_blue(obs, given: dict | None):
    """``obs`` with the blue box out of every image (no pixel) and ``given`` as given."""
    frames = copy.deepcopy(obs.frames)
    blue = next(b for b in scene.BOXES if b.name == "blue")
    for cam in frames["cameras"].values():
        mine = cam["segmentation"] == blue.id
        cam["segmentation"][mine] = 0
        cam["rgb"][mine] = 128  # grey: no colour either
    if given is not None:
        frames["given"] = given
    return dataclasses.replace(obs, frames=frames)


@pytest.mark.parametrize("segmenter", ["sim", "color"])
def test_a_given_object_passes_through_exact_and_unseen(segmenter):
    obs = scene.observation()
    where = np.array([0.05, 0.1, 0.02])
    src = RgbdPerception(segmenter=segmenter)
    src.reset(scene.task())
    out = src.observe(_hidden_blue(obs, {"blue": where.tolist()}))
    np.testing.assert_allclose(out.keypoints["blue"], where)
    assert out.keypoint_age["blue"] == 0.0
    assert out.keypoint_confidence["blue"] == 1.0
    others = [b.name for b in scene.BOXES if b.name != "blue"]
    for name in others:  # the other boxes are still estimated from the images
        assert np.linalg.norm(out.keypoints[name] - obs.keypoints[name]) < 0.003
    summary = src.summary()
    assert summary["given"] == ["blue"]
    assert "blue" not in summary["keypoint_error_by_keypoint"]
    assert "blue" not in summary["size_source"]


def test_without_given_nothing_is_given_and_a_hidden_object_is_missing():
    obs = scene.observation()
    src = RgbdPerception()
    src.reset(scene.task())
    out = src.observe(_hidden_blue(obs, None))
    assert "blue" not in out.keypoints
    assert src.summary()["given"] == []
    src.reset(scene.task())
    out = src.observe(obs)
    assert set(out.keypoints) == set(obs.keypoints)


def test_a_given_position_that_is_not_a_point_is_an_error():
    obs = scene.observation()
    src = RgbdPerception()
    src.reset(scene.task())
    with pytest.raises(GocError, match=r"frames\['given'\]\['blue'\]"):
        src.observe(_hidden_blue(obs, {"blue": [0.0, 0.1]}))

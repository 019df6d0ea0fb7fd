"""perception=rgbd measures a body's size where nobody gives it (goc_framework.perception.sizes).

The oracle is the synthetic RGB-D scene of goc_framework.testing.scene: its boxes' true half
extents and centres, and the renderer that draws them.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from goc_framework.errors import ConfigError
from goc_framework.perception.rgbd import MEASURE_SAMPLES, RgbdPerception
from goc_framework.testing import scene

FRAMES = MEASURE_SAMPLES + 2
"""Frames of a still scene: the first has no rest to compare with."""


def _canonical(half: np.ndarray) -> np.ndarray:
    """Half extents as measured: the longer side across first, then the height."""
    return np.array([max(half[0], half[1]), min(half[0], half[1]), half[2]])


def _task_without_sizes():
    """The scene's task with no ``scene`` (a world's own env: the task file gives no size)."""
    task = scene.task()
    return dataclasses.replace(task, scene=None)


def _frames_without_sizes(frames):
    frames = copy.copy(frames)
    frames["objects"] = {
        n: {**o, "half": None, "half_source": None} for n, o in frames["objects"].items()
    }
    return frames


def _run(src: RgbdPerception, obs, frames: int = FRAMES):
    out = None
    for _ in range(frames):
        out = src.observe(obs)
    assert out is not None
    return out


def _errors(out, obs, names):
    return {k: float(np.linalg.norm(out.keypoints[k] - obs.keypoints[k])) for k in names}


@pytest.mark.parametrize("segmenter", ["sim", "color"])
def test_measured_sizes_are_the_true_ones_and_locate_as_well(segmenter):
    names = [b.name for b in scene.BOXES]
    obs = scene.observation()
    given = RgbdPerception(segmenter=segmenter)
    given.reset(scene.task())
    want = _errors(_run(given, obs), obs, names)
    src = RgbdPerception(segmenter=segmenter, sizes="measure")
    src.reset(scene.task())
    got = _errors(_run(src, obs), obs, names)
    summary = src.summary()
    for box in scene.BOXES:
        assert summary["size_source"][box.name] == "measured"
        np.testing.assert_allclose(
            summary["half_m"][box.name], _canonical(box.half), atol=1.5e-3, err_msg=box.name
        )
        assert got[box.name] <= want[box.name] + 1e-3, (box.name, got, want)
    assert given.summary()["size_source"] == dict.fromkeys(names, "task")


def test_auto_measures_where_neither_task_nor_world_gives_a_size():
    obs = scene.observation()
    obs = dataclasses.replace(obs, frames=_frames_without_sizes(obs.frames))
    src = RgbdPerception()
    src.reset(_task_without_sizes())
    out = src.observe(obs)
    assert set(src.summary()["size_source"].values()) == {"none"}
    first = _errors(out, obs, ["red"])["red"]
    out = _run(src, obs)
    assert set(src.summary()["size_source"].values()) == {"measured"}
    errors = _errors(out, obs, [b.name for b in scene.BOXES])
    assert max(errors.values()) < 2e-3 < first  # the mean of the points lies on near faces


def test_auto_takes_the_world_size_where_the_task_gives_none():
    obs = scene.observation()
    frames = copy.copy(obs.frames)
    frames["objects"] = {n: {**o, "half_source": "world"} for n, o in frames["objects"].items()}
    src = RgbdPerception()
    src.reset(_task_without_sizes())
    src.observe(dataclasses.replace(obs, frames=frames))
    summary = src.summary()
    assert set(summary["size_source"].values()) == {"world"}
    for box in scene.BOXES:
        np.testing.assert_allclose(summary["half_m"][box.name], box.half)


def _stacked_scene():
    """Green (half 20 x 30 x 20 mm) stood on blue (half 30 mm), red beside them."""
    red, green, blue = scene.BOXES
    green = dataclasses.replace(green, centre=np.array([-0.1, 0.0, 0.08]))
    boxes = (red, green, blue)
    cams = {name: scene.render(e, boxes) for name, e in scene.CAMERAS.items()}
    objects = {b.name: {"id": b.id, "half": None, "color": list(b.color)} for b in boxes}
    obs = scene.observation()
    truth = {**obs.keypoints, "green": green.centre.copy()}
    return boxes, dataclasses.replace(
        obs, keypoints=truth, frames={"cameras": cams, "objects": objects}
    )


@pytest.mark.parametrize("segmenter", ["sim", "color"])
@pytest.mark.parametrize("below", ["given", "withheld"])
def test_a_stacked_box_is_measured_from_the_box_below_not_the_table(segmenter, below):
    """Green's height from blue's top (0.06 m), not the table's: 0.05 would be wrong.

    Blue's top supports green whether blue's size is the world's (``given``) or unknown
    (green hides part of blue's top face, so blue is not measured).
    """
    boxes, obs = _stacked_scene()
    if below == "given":
        objects = copy.deepcopy(obs.frames["objects"])
        objects["blue"].update(half=boxes[2].half.tolist(), half_source="world")
        obs = dataclasses.replace(obs, frames={**obs.frames, "objects": objects})
    src = RgbdPerception(segmenter=segmenter)
    src.reset(_task_without_sizes())
    out = _run(src, obs)
    summary = src.summary()
    for box in boxes[:2]:
        np.testing.assert_allclose(summary["half_m"][box.name], _canonical(box.half), atol=1.5e-3)
    assert summary["size_source"] == {
        "red": "measured",
        "green": "measured",
        "blue": "world" if below == "given" else "none",
    }
    for name in ("red", "green"):
        assert np.linalg.norm(out.keypoints[name] - obs.keypoints[name]) < 2e-3, name


def test_a_size_is_kept_once_measured():
    obs = scene.observation()
    src = RgbdPerception(sizes="measure")
    src.reset(scene.task())
    _run(src, obs)
    kept = copy.deepcopy(src.summary()["half_m"])
    red = scene.BOXES[0]
    bigger = dataclasses.replace(red, half=red.half * 1.2)
    boxes = (bigger, *scene.BOXES[1:])
    cams = {name: scene.render(e, boxes) for name, e in scene.CAMERAS.items()}
    _run(src, dataclasses.replace(obs, frames={**obs.frames, "cameras": cams}))
    assert src.summary()["half_m"] == kept


def test_an_unknown_sizes_value_is_a_config_error_naming_the_choices():
    with pytest.raises(ConfigError, match=r"perception\.sizes.*bogus.*auto, measure"):
        RgbdPerception(sizes="bogus")

"""Segmenters: conformance of every installed one on rendered frames, the color segmenter's
parts (table plane, colour errors, prior, shading), and their use by ``perception=rgbd``.

The frames (``tests/data/segmenter_frames.npz``, ``tools/make_segmenter_frames.py``) are
ManiSkill's: lit, shaded, two cameras, with the simulator's segmentation as the oracle.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from goc_framework import registry
from goc_framework.errors import ConfigError, GocError
from goc_framework.interfaces.world import Observation
from goc_framework.model.task_file import load_task
from goc_framework.perception.rgbd import RgbdPerception
from goc_framework.perception.segmenters import (
    ObjectInfo,
    Segmenter,
    create_segmenter,
    segmenter_names,
)
from goc_framework.perception.segmenters.plane import fit_plane

DATA = Path(__file__).resolve().parent / "data" / "segmenter_frames.npz"
SCENES = ("stack", "occluded", "pour")
MIN_IOU = 0.75
"""Smallest IoU with the simulator's mask (the depth gate drops a cube's lowest 6 mm)."""


def load_scene(scene: str) -> tuple[dict[str, Any], dict[str, ObjectInfo], dict[str, np.ndarray]]:
    """``(frames, objects, truth)`` of one scene of the fixture."""
    data = np.load(DATA)
    cams: dict[str, dict[str, Any]] = {}
    for key in data.files:
        parts = key.split("/")
        if parts[0] == scene and len(parts) == 3:
            value = data[key]
            if parts[2] == "depth":
                value = value.astype(float) / 1000.0
            cams.setdefault(parts[1], {})[parts[2]] = value
    raw = json.loads(str(data[f"{scene}/objects"]))
    objects = {
        n: ObjectInfo(n, o["id"], np.asarray(o["half"], float), tuple(o["color"]))
        for n, o in raw.items()
    }
    truth = {k: np.asarray(v, float) for k, v in json.loads(str(data[f"{scene}/truth"])).items()}
    frames = {"cameras": cams, "objects": {n: dict(o) for n, o in raw.items()}}
    return frames, objects, truth


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum()) / max(int((a | b).sum()), 1)


def sim_masks(frames: dict[str, Any], objects: dict[str, ObjectInfo]) -> dict[str, dict]:
    return {
        cam: {n: np.asarray(c["segmentation"]) == o.id for n, o in objects.items()}
        for cam, c in frames["cameras"].items()
    }


# ------------------------------------------------------------------ conformance (every one)
@pytest.mark.parametrize("name", segmenter_names())
@pytest.mark.parametrize("scene", SCENES)
def test_every_segmenter_finds_every_visible_object(name: str, scene: str) -> None:
    frames, objects, _ = load_scene(scene)
    segmenter = create_segmenter(name)
    assert isinstance(segmenter, Segmenter) and segmenter.name == name
    segmenter.reset(objects)
    out = segmenter.segment(frames, objects)
    truth = sim_masks(frames, objects)
    assert set(out) == set(frames["cameras"])
    checked = 0
    for cam, masks in out.items():
        for obj, want in truth[cam].items():
            if want.sum() < 30:
                continue  # a sliver: no segmenter is asked to find it
            mask = masks[obj]
            assert mask.pixels.shape == want.shape and mask.pixels.dtype == bool
            # a whole view of the object: no doubt (1.0 measured for sim and color)
            assert mask.confidence == pytest.approx(1.0, abs=1e-9), (name, cam, obj)
            assert iou(mask.pixels, want) >= MIN_IOU, (cam, obj, iou(mask.pixels, want))
            checked += 1
    assert checked >= 2 * len(objects) - 1  # nearly every object in both cameras


def test_sim_masks_are_the_segmentation_image_exactly() -> None:
    frames, objects, _ = load_scene("pour")
    out = create_segmenter("sim").segment(frames, objects)
    for cam, masks in sim_masks(frames, objects).items():
        for obj, want in masks.items():
            assert np.array_equal(out[cam][obj].pixels, want)
            assert out[cam][obj].confidence == 1.0


def test_sim_names_the_camera_without_segmentation() -> None:
    frames, objects, _ = load_scene("stack")
    del frames["cameras"]["base_camera"]["segmentation"]
    with pytest.raises(GocError, match=r"camera 'base_camera' has none.*segmenter=color"):
        create_segmenter("sim").segment(frames, objects)


# ------------------------------------------------------------------ the color segmenter
def test_color_holds_up_under_dimmer_light() -> None:
    frames, objects, _ = load_scene("stack")
    for cam in frames["cameras"].values():
        cam["rgb"] = (cam["rgb"].astype(float) * 0.55).astype(np.uint8)  # 45 % less light
    out = create_segmenter("color").segment(frames, objects)
    truth = sim_masks(frames, objects)
    for cam, masks in out.items():
        for obj, mask in masks.items():
            assert iou(mask.pixels, truth[cam][obj]) >= MIN_IOU, (cam, obj)


def test_color_keeps_the_blob_nearest_the_prior() -> None:
    frames, objects, truth = load_scene("stack")
    for cam in frames["cameras"].values():  # paint the green cube red: two red blobs
        green = cam["segmentation"] == objects["green"].id
        cam["rgb"][green] = cam["rgb"][cam["segmentation"] == objects["red"].id].mean(axis=0)
    one = {"red": objects["red"]}
    seg = create_segmenter("color")
    masks = sim_masks(frames, objects)
    for prior, want in (("red", "red"), ("green", "green")):
        out = seg.segment(frames, one, {"red": truth[prior]})
        for cam in out:
            assert iou(out[cam]["red"].pixels, masks[cam][want]) >= MIN_IOU, (prior, cam)
            assert out[cam]["red"].confidence < 0.7  # the other red blob is not ours


def test_a_colour_the_first_frame_lacks_is_an_error_naming_it() -> None:
    frames, objects, _ = load_scene("stack")
    wrong = dict(objects, blue=dataclasses.replace(objects["blue"], color=(0.9, 0.75, 0.1)))
    seg = create_segmenter("color")
    seg.reset(wrong)
    with pytest.raises(ConfigError) as err:
        seg.segment(frames, wrong)
    text = str(err.value)
    assert "object 'blue', colour yellow (0.90, 0.75, 0.10), matches nothing" in text
    assert "first frame" in text and "holds above the table: " in text
    for shown in ("red", "green", "blue"):
        assert f"{shown} " in text.split("holds above the table: ")[1]


def test_an_object_without_a_colour_is_an_error_naming_perception_colors() -> None:
    frames, objects, _ = load_scene("stack")
    bare = dict(objects, red=dataclasses.replace(objects["red"], color=None))
    with pytest.raises(
        ConfigError, match=r"no colour for object\(s\) \['red'\].*perception.colors"
    ):
        create_segmenter("color").segment(frames, bare)


def test_the_table_plane_fit_ignores_outliers() -> None:
    rng = np.random.default_rng(3)
    n_in, n_out = 1500, 900  # 37.5 % outliers: objects, arms, the floor
    xy = rng.uniform(-0.5, 0.5, (n_in, 2))
    normal = np.array([0.02, -0.03, 1.0]) / np.linalg.norm([0.02, -0.03, 1.0])
    z = (-0.01 - normal[0] * xy[:, 0] - normal[1] * xy[:, 1]) / normal[2]  # n.p + 0.01 = 0
    table = np.column_stack([xy, z + rng.normal(0, 0.0008, n_in)])
    clutter = np.column_stack([rng.uniform(-0.5, 0.5, (n_out, 2)), rng.uniform(0.0, 0.3, n_out)])
    cloud = rng.permutation(np.vstack([table, clutter]))
    plane = fit_plane(cloud, tol=0.003)
    assert np.degrees(np.arccos(min(1.0, float(plane.normal @ normal)))) < 0.5
    assert abs(plane.offset - 0.01) < 1e-3
    assert 0.55 < plane.inlier_fraction < 0.7
    assert np.abs(plane.height(table)).max() < 0.004
    # the check can fail: a least-squares plane through everything lies centimetres off
    centre = cloud.mean(axis=0)
    lsq = np.linalg.svd(cloud - centre)[2][-1]
    assert np.abs((table - centre) @ lsq).mean() > 0.03


def test_the_table_plane_fit_needs_points() -> None:
    with pytest.raises(GocError, match="fewer than the 50"):
        fit_plane(np.zeros((10, 3)))


# ------------------------------------------------------------------ the slot
def test_an_unknown_segmenter_names_it_and_lists_the_installed_ones() -> None:
    assert {"sim", "color"} <= set(segmenter_names())
    with pytest.raises(ConfigError, match=r"segmenter='sam2' is not a segmenter; valid: .*color"):
        RgbdPerception(segmenter="sam2")
    with pytest.raises(GocError, match=r"perception\.segmenter='sam2'.*valid: color, sim"):
        registry.create("perception", "rgbd", config_key="perception", segmenter="sam2")
    with pytest.raises(ConfigError, match=r"segmenter_params.*no parameter\(s\) bogus"):
        RgbdPerception(segmenter="color", segmenter_params={"bogus": 1})


def test_degraded_passes_segmenter_parameters_to_its_source() -> None:
    made = registry.create(
        "perception", "degraded", source="rgbd", source_params={"segmenter": "color"}
    )
    assert made.inner.segmenter.name == "color"
    with pytest.raises(ConfigError, match=r"source_params.*segmenter='nope'"):
        registry.create(
            "perception", "degraded", source="rgbd", source_params={"segmenter": "nope"}
        )


def test_perception_colors_must_name_objects_of_the_task() -> None:
    perception = RgbdPerception(segmenter="color", colors={"purple_cube": "purple"})
    with pytest.raises(ConfigError, match=r"\['purple_cube'\]; valid: blue, green, red"):
        perception.reset(load_task("block_stacking"))
    with pytest.raises(ConfigError, match=r"colors.red: unknown colour 'pinkish'"):
        RgbdPerception(colors={"red": "pinkish"})


# ------------------------------------------------------------------ rgbd with each segmenter
def observation(frames: dict[str, Any], truth: dict[str, np.ndarray]) -> Observation:
    return Observation(
        0.0, np.zeros((2, 4)), np.zeros((2, 4)), np.zeros(2, bool), truth, frames=frames
    )


@pytest.mark.parametrize("name", segmenter_names())
def test_rgbd_estimates_pick_and_pour_with_its_handle(name: str) -> None:
    frames, _, truth = load_scene("pour")
    perception = RgbdPerception(segmenter=name)
    perception.reset(load_task("pick_and_pour"))  # offset keypoints are accepted now
    est = perception.observe(observation(frames, truth))
    for key in ("cup", "container", "handle"):
        assert np.linalg.norm(est.keypoints[key] - truth[key]) < 0.004, key
    summary = perception.summary()
    assert summary["segmenter"] == name and summary["keypoint_error_max_m"] < 0.004
    assert summary["keypoint_error_by_keypoint"]["handle"]["observed_fraction"] == 1.0


def test_colors_override_what_the_world_says() -> None:
    frames, _, truth = load_scene("stack")
    for info in frames["objects"].values():
        info["color"] = None  # ManiSkill's own env ids know no colours
    colors = {"red": "red", "green": "green", "blue": [0.15, 0.3, 0.85]}
    perception = RgbdPerception(segmenter="color", colors=colors)
    perception.reset(dataclasses.replace(load_task("block_stacking"), scene={}))
    est = perception.observe(observation(frames, truth))
    for key in colors:
        assert np.linalg.norm(est.keypoints[key] - truth[key]) < 0.003, key


def test_a_tipped_box_is_not_observed_but_an_upright_one_is() -> None:
    task = load_task("pick_and_pour")
    world = registry.create("env", "kinematic", cameras=True, num_cameras=2)
    upright = world.reset(task, 0)
    cup = world._state.bodies["cup"]
    cup.centre[2] += 0.1  # lifted, then tipped to pour: its top face is no top face
    cup.tilt = 0.8
    tipped = world._observe()
    for first, seen in ((tipped, False), (upright, True)):
        perception = RgbdPerception(segmenter="color")
        perception.reset(task)  # a first sight: no earlier estimate to hold to
        est = perception.observe(first)
        assert ("cup" in est.keypoints) == seen and "container" in est.keypoints

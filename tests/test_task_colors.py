"""Object colours in task files (``scene.objects.NAME.color``): validation, defaults, rendering."""

from __future__ import annotations

import colorsys
import copy

import numpy as np
import pytest
import yaml

from goc_framework import TaskFileError, registry
from goc_framework.errors import ConfigError
from goc_framework.model.colors import PALETTE, describe_color, parse_color
from goc_framework.model.scene import parse_objects
from goc_framework.model.task_file import builtin_task_dir, load_task, parse_task

BASE = yaml.safe_load((builtin_task_dir() / "block_stacking.yaml").read_text())


def with_color(value: object, name: str = "red") -> dict:
    data = copy.deepcopy(BASE)
    data["scene"]["objects"][name]["color"] = value
    return data


@pytest.mark.parametrize(
    ("value", "want"),
    [("blue", PALETTE["blue"]), ("Yellow", PALETTE["yellow"]), ([0.2, 0.4, 1], (0.2, 0.4, 1.0))],
)
def test_a_palette_name_or_rgb_in_0_1_is_read(value: object, want: tuple) -> None:
    task = parse_task(with_color(value), "t.yaml")
    specs = {s.name: s for s in parse_objects(task.scene["objects"])}
    assert specs["red"].color == pytest.approx(want)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("pinkish", r"unknown colour 'pinkish'; valid: a name \(black, blue, .*\) or \[r, g, b\]"),
        ([1.0, 0.0, 2.0], r"each in 0-1, got '\[1.0, 0.0, 2.0\]'"),
        ([1.0, 0.0], r"\[r, g, b\] with each in 0-1"),
        ([True, 0, 0], r"\[r, g, b\] with each in 0-1"),
        ([0.5, float("nan"), 0.1], r"must be a finite number|each in 0-1"),
        ({"r": 1}, r"\[r, g, b\] with each in 0-1"),
    ],
)
def test_a_bad_colour_names_the_file_entry_and_the_palette(value: object, message: str) -> None:
    with pytest.raises(TaskFileError, match=r"t\.yaml: scene\.objects\.red\.color.*") as err:
        parse_task(with_color(value), "t.yaml")
    assert err.match(message)


def test_objects_without_a_colour_get_the_palette_in_scene_order() -> None:
    specs = parse_objects(load_task("block_stacking").scene["objects"])
    assert [s.color for s in specs] == [PALETTE["red"], PALETTE["green"], PALETTE["blue"]]


def test_colour_descriptions_name_the_nearest_palette_colour() -> None:
    assert describe_color(PALETTE["red"]) == "red (0.85, 0.15, 0.15)"
    assert describe_color((0.1, 0.2, 0.9)) == "[0.10, 0.20, 0.90] (near blue)"
    with pytest.raises(ConfigError, match=r"perception\.colors\.x: unknown colour"):
        parse_color("nope", "perception.colors.x")


def test_the_kinematic_world_renders_an_object_in_its_colour() -> None:
    task = parse_task(with_color("yellow", "green"), "t.yaml")
    world = registry.create("env", "kinematic", cameras=True, num_cameras=1)
    frames = world.reset(task, 0).frames
    cam = next(iter(frames["cameras"].values()))
    info = frames["objects"]["green"]
    assert info["color"] == PALETTE["yellow"]
    pixels = cam["rgb"][cam["segmentation"] == info["id"]].astype(float) / 255
    hues = np.array([colorsys.rgb_to_hsv(*p)[0] for p in pixels])
    want = colorsys.rgb_to_hsv(*PALETTE["yellow"])[0]
    assert len(pixels) > 20 and np.all(np.abs(hues - want) < 0.02)  # shaded, same hue

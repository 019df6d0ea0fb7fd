"""ManiSkill renders every object in its task-file colour, and the color segmenter finds it."""

from __future__ import annotations

import colorsys
import copy

import numpy as np
import pytest
import yaml

from goc_framework.model.colors import PALETTE
from goc_framework.model.task_file import builtin_task_dir, parse_task
from goc_framework.perception.rgbd import RgbdPerception


@pytest.mark.slow
def test_an_object_renders_in_its_colour_and_the_color_segmenter_finds_it():
    from goc_maniskill.world import ManiSkillWorld

    data = yaml.safe_load((builtin_task_dir() / "block_stacking.yaml").read_text())
    data = copy.deepcopy(data)
    data["scene"]["objects"]["red"]["color"] = "purple"  # red and blue swap for purple, ...
    data["scene"]["objects"]["blue"]["color"] = [0.9, 0.75, 0.1]  # ... and yellow
    task = parse_task(data, "colours.yaml")
    world = ManiSkillWorld(cameras=True)
    try:
        obs = world.reset(task, 0)
        for name, want in (("red", PALETTE["purple"]), ("blue", (0.9, 0.75, 0.1))):
            info = obs.frames["objects"][name]
            assert info["color"] == want
            hues = []
            for cam in obs.frames["cameras"].values():
                rgb = cam["rgb"][cam["segmentation"] == info["id"]].astype(float) / 255
                hues += [colorsys.rgb_to_hsv(*p)[0] for p in rgb if max(p) > 0.2]
            dh = np.abs(np.array(hues) - colorsys.rgb_to_hsv(*want)[0])
            assert np.median(np.minimum(dh, 1 - dh)) < 0.03, name  # lit and shaded, same hue
        src = RgbdPerception(segmenter="color")
        src.reset(task)
        out = src.observe(obs)
        for k in ("red", "green", "blue"):
            assert np.linalg.norm(out.keypoints[k] - obs.keypoints[k]) < 3e-3, k
    finally:
        world.close()

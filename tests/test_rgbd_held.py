"""perception=rgbd does not observe a held box whose visible face does not pin its centre.

A box in a closed gripper moves with it; the centre of a partly seen face nearest the last
estimate then trails it (ManiSkill's TwoRobotStackCube-v1: a hand camera sees the cube it
holds close up, cut by fingers and image border, and the estimate was 16 mm off). The oracle
is the synthetic scene of goc_framework.testing.scene, re-rendered with the box moved.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from goc_framework.perception.rgbd import RgbdPerception
from goc_framework.perception.segmenters.color import camera_points
from goc_framework.testing import scene

MOVE = 0.005
"""How far [m] the red box moves along ``x`` between the two frames."""
CUT = 0.012
"""How much [m] of the moved box's top face, on its leading (``+x``) side, no camera sees."""


def _moved_and_cut():
    """The scene with the red box moved by MOVE and its leading CUT hidden, and its truth."""
    red = next(b for b in scene.BOXES if b.name == "red")
    moved = dataclasses.replace(red, centre=red.centre + np.array([MOVE, 0.0, 0.0]))
    boxes = tuple(moved if b.name == "red" else b for b in scene.BOXES)
    frames = scene.frames()
    for name, ext in scene.CAMERAS.items():
        cam = scene.render(ext, boxes)
        pts = camera_points(cam)
        top = moved.centre[2] + red.half[2]
        with np.errstate(invalid="ignore"):
            lead = pts[..., 0] > moved.centre[0] + red.half[0] - CUT
            hidden = (cam["segmentation"] == red.id) & lead & (pts[..., 2] > top - 0.004)
        cam["segmentation"][hidden] = 0  # as if a finger over the face hid its lead
        frames["cameras"][name] = cam
    return frames, moved.centre


def _observe_held(closed: bool):
    obs = scene.observation()
    src = RgbdPerception()
    src.reset(scene.task())
    first = src.observe(obs)  # at rest, seen whole: the estimate to trail from
    assert np.linalg.norm(first.keypoints["red"] - obs.keypoints["red"]) < 0.002
    frames, truth = _moved_and_cut()
    q = np.array(obs.q, float)
    q[0, :3] = truth  # the gripper at the box it holds
    keypoints = {**obs.keypoints, "red": truth}
    held = dataclasses.replace(
        obs, q=q, gripper_closed=np.array([closed]), keypoints=keypoints, frames=frames
    )
    return src, src.observe(held), truth


def test_a_held_box_whose_face_does_not_pin_it_is_not_observed():
    src, out, _ = _observe_held(closed=True)
    assert src.best["red"] > 0
    assert "red" not in out.keypoints  # the planner carries it with its gripper
    assert {"green", "blue"} <= set(out.keypoints)  # the others as before


def test_the_same_view_without_a_grip_keeps_the_consistent_estimate():
    # at rest (no gripper holds it) the last estimate inside the consistent set is kept:
    # here, having moved, it trails by MOVE; that is what a held box must not report
    _, out, truth = _observe_held(closed=False)
    assert np.linalg.norm(out.keypoints["red"] - truth) == pytest.approx(MOVE, abs=0.002)


def test_a_held_box_seen_whole_is_observed():
    obs = scene.observation()
    src = RgbdPerception()
    src.reset(scene.task())
    src.observe(obs)
    q = np.array(obs.q, float)
    q[0, :3] = obs.keypoints["red"]
    out = src.observe(dataclasses.replace(obs, q=q, gripper_closed=np.array([True])))
    assert np.linalg.norm(out.keypoints["red"] - obs.keypoints["red"]) < 0.002

"""rgbd's body fits with stray points: pixels that took a body's colour across an occluding
edge (a JPEG's chroma bleeds by a pixel or two) but carry the depth of what lies in front.

ManiSkill pick-and-pour seed 3 with JPEG colour: one such pixel of a robot link, 18 cm in
front of the cup, back-projected 13 cm above the cup's top; it alone made the top face, so
99.4 % of the cup's points lay outside its box and the cup was never observed. The oracle
here is the pose the scene is rendered at, not a recorded estimate.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from goc_kinematic.render import Box, Camera, render
from goc_kinematic.views import make_cameras
from goc_test_helpers import observe

from goc_framework import load_task
from goc_framework.model.scene import ObjectSpec, parse_objects
from goc_framework.perception.pose import body_point, rotz, wrap
from goc_framework.perception.rgbd import RgbdPerception, densest_window, upright_points

TASK = load_task("pick_and_pour")
SPECS: dict[str, ObjectSpec] = {s.name: s for s in parse_objects(TASK.scene["objects"])}
IDS = {"cup": 10, "container": 11}
LINK_ID = 2
"""Segmentation id of the occluder (a gripper's, as in the kinematic world)."""
POSES = {
    "cup": (np.array([0.06, -0.12, 0.035]), 0.4),
    "container": (np.array([-0.02, 0.05, 0.04]), -2.0),
}
"""Body -> true centre [m] and yaw [rad]."""
HANDLE = np.asarray(TASK.keypoints["handle"].offset, float)
"""The task's ``handle`` keypoint's offset on the container [m]."""


def body_boxes(name: str) -> list[Box]:
    """Body ``name`` at its pose in :data:`POSES`: its box, and its handle's with its id."""
    spec, (centre, yaw) = SPECS[name], POSES[name]
    rot = rotz(yaw)
    boxes = [Box(centre, spec.half, rot, IDS[name], (200, 40, 40))]
    handle = spec.handle_box()
    if handle is not None:
        boxes.append(Box(centre + rot @ handle[0], handle[1], rot, IDS[name], (200, 40, 40)))
    return boxes


def link_in_front(camera: Camera, name: str) -> Box:
    """A 3 cm box (a robot link) 60 % of the way from ``camera`` to beside the body's top."""
    centre, _ = POSES[name]
    spec = SPECS[name]
    side = 1.15 * float(np.linalg.norm(spec.half[:2])) * camera.extrinsic[0, :3]  # image right
    edge = centre + np.array([0.0, 0.0, spec.half[2]]) + side
    at = camera.centre + 0.6 * (edge - camera.centre)
    return Box(at, np.full(3, 0.015), np.eye(3), LINK_ID, (60, 60, 70))


def bleed(seg: np.ndarray, body: int) -> np.ndarray:
    """``seg`` with the occluder's pixels 8-adjacent to body ``body``'s relabelled as it."""
    mask = seg == body
    grown = mask.copy()
    for dv in (-1, 0, 1):
        for du in (-1, 0, 1):
            grown |= np.roll(np.roll(mask, dv, axis=0), du, axis=1)
    out = seg.copy()
    out[grown & (seg == LINK_ID)] = body
    return out


def frames(name: str, bled: bool) -> tuple[dict[str, dict], int]:
    """Two cameras' frames of body ``name`` behind a link; how many pixels bled into it."""
    cams, bled_px = {}, 0
    for cam in make_cameras(256, 2, 0.0):
        frame = render(cam, [*body_boxes(name), link_in_front(cam, name)], [], 0.0)
        if bled:
            seg = bleed(frame["segmentation"], IDS[name])
            bled_px += int(np.sum(seg != frame["segmentation"]))
            frame["segmentation"] = seg
        cams[cam.name] = frame
    objects = {
        n: {"id": IDS[n], "half": SPECS[n].half.copy(), "color": (0.85, 0.15, 0.15)} for n in IDS
    }
    return {"cameras": cams, "objects": objects}, bled_px


def first_estimate(name: str, bled: bool) -> tuple[dict[str, np.ndarray], float | None]:
    """rgbd's keypoints of the first frame of body ``name`` and its yaw [rad]."""
    perception = RgbdPerception()
    perception.reset(TASK)
    fr, _ = frames(name, bled)
    obs = dataclasses.replace(observe([[0.0, -0.6, 0.3, 0.0], [0.0, 0.6, 0.3, 0.0]], {}), frames=fr)
    return perception.observe(obs).keypoints, perception.yaw.get(name)


@pytest.mark.parametrize("name", ["cup", "container"])
def test_pixels_bled_from_a_link_in_front_leave_the_pose_where_it_is(name: str) -> None:
    _, bled_px = frames(name, True)
    assert bled_px >= 40  # a strip along the link's edge in each camera, not a lone pixel
    centre, yaw = POSES[name]
    clean, clean_yaw = first_estimate(name, bled=False)
    assert np.linalg.norm(clean[name] - centre) < 0.003  # the scene is measurable
    est, psi = first_estimate(name, bled=True)
    assert name in est, "the bled pixels hid the body"
    assert np.linalg.norm(est[name] - centre) < 0.003
    np.testing.assert_allclose(est[name], clean[name], atol=1e-9)  # as if nothing had bled
    assert psi == pytest.approx(clean_yaw)
    if name == "container":  # its handle gives the yaw over the full turn
        assert abs(float(wrap(psi - yaw))) < np.radians(1.0)
        want = body_point(centre, yaw, HANDLE)
        assert np.linalg.norm(est["handle"] - want) < 0.004


def test_the_densest_window_keeps_every_value_of_any_fullest_window() -> None:
    body = np.linspace(0.80, 0.86, 30)
    values = np.concatenate([[0.62, 0.63], body, [1.5]])  # in front, the body, far behind
    keep = densest_window(values, 0.1)
    np.testing.assert_array_equal(keep, [False, False, *[True] * 30, False])
    # two fullest windows, [0, 1] and [1, 2]: both are kept
    np.testing.assert_array_equal(densest_window(np.array([0.0, 1.0, 2.0]), 1.0), [1, 1, 1])
    assert densest_window(np.zeros(0), 1.0).shape == (0,)


def test_upright_points_drop_what_lies_above_the_body_only() -> None:
    half = SPECS["cup"].half
    g = np.linspace(-1, 1, 9)
    body = np.array([(x, y, z) for x in g for y in g for z in g]) * half + [0.1, 0.0, 0.035]
    above = np.array([[0.0, 0.1, 0.2], [0.0, 0.1, 0.21]])  # 13 cm over the top
    kept = upright_points(np.vstack([body, above]), half)
    np.testing.assert_array_equal(kept, body)  # every point of the body is kept

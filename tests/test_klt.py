"""perception=klt: cloth corners tracked by pyramidal Lucas-Kanade on synthetic and world frames."""

from __future__ import annotations

import numpy as np
import pytest
from goc_kinematic.render import (
    Box,
    Camera,
    Mesh,
    checker_texture,
    grid_mesh,
    intrinsic,
    look_at,
    render,
)
from goc_kinematic.world import KinematicWorld

from goc_framework import load_task, registry
from goc_framework.errors import GocError
from goc_framework.experiments.episode import run_episode
from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import Agent, KeypointSpec, TaskGraph
from goc_framework.mpc.planner import GocMpcPlanner
from goc_framework.perception.klt import KltPerception

CLOTH_ID = 9
SIZE, HEIGHT = 96, 0.8
CAM = Camera(
    "top", intrinsic(SIZE, SIZE, np.deg2rad(40)), look_at([0, 0, HEIGHT], [0, 0, 0]), SIZE, SIZE
)
PX = CAM.intrinsic[0, 0] / HEIGHT  # pixels per metre on the table
TASK = TaskGraph(
    "patch",
    (Agent("a", base=np.array([0.0, -0.6, 0.0])),),
    {
        "c": KeypointSpec("c", object="patch", corner=(1, 1)),
        "d": KeypointSpec("d", object="patch", corner=(-1, -1)),
        "goal": KeypointSpec("goal", position=np.array([0.0, 0.0, 0.0])),
    },
    (),
    {},
    (),
)


def patch_frames(shift: np.ndarray, occluder: np.ndarray | None = None) -> tuple[dict, dict]:
    """A textured 12 cm square on the table at ``shift`` [m], seen from straight above."""
    nx = 7
    g = np.linspace(-0.06, 0.06, nx)
    xx, yy = np.meshgrid(g, g, indexing="ij")
    verts = np.stack([xx.ravel() + shift[0], yy.ravel() + shift[1], np.full(nx * nx, 0.002)], 1)
    tris, uv = grid_mesh(nx, nx)
    boxes = (
        [] if occluder is None else [Box(occluder, np.full(3, 0.02), np.eye(3), 3, (40, 40, 40))]
    )
    frame = render(CAM, boxes, [Mesh(verts, tris, uv, checker_texture(1), CLOTH_ID)], 0.0)
    truth = {"c": verts[-1], "d": verts[0], "goal": np.zeros(3)}
    return {"cameras": {"top": frame}, "objects": {"patch": {"id": CLOTH_ID, "half": None}}}, truth


def observation(t: float, frames: dict, truth: dict) -> Observation:
    q = np.array([[0.0, -0.4, 0.3, 0.0]])
    return Observation(t, q, np.zeros((1, 4)), np.zeros(1, bool), truth, frames=frames)


def test_tracks_a_moving_textured_patch_within_a_pixel() -> None:
    src = KltPerception()
    src.reset(TASK)
    step = np.array([0.0023, 0.0011])  # about 0.3 px per frame in each direction
    for k in range(30):
        frames, truth = patch_frames(k * step)
        seen = src.observe(observation(0.05 * k, frames, truth))
        for name in ("c", "d"):
            assert name in seen.keypoints, f"{name} lost in frame {k}"
            err_px = np.linalg.norm(seen.keypoints[name][:2] - truth[name][:2]) * PX
            assert err_px < 1.0, f"{name}: {err_px:.2f} px off in frame {k}"
            assert 0.0 < seen.keypoint_confidence[name] <= 1.0
    assert np.allclose(seen.keypoints["goal"], 0.0)
    summary = src.summary()
    assert summary["corner_error_mean_m"] < 1.0 / PX
    assert summary["tracking"]["tracked"] == 60


def test_a_lost_corner_is_not_delivered_and_is_redetected() -> None:
    src = KltPerception()
    src.reset(TASK)
    frames, truth = patch_frames(np.zeros(2))
    src.observe(observation(0.0, frames, truth))
    hidden, _ = patch_frames(np.zeros(2), occluder=truth["c"] + np.array([0.0, 0.0, 0.05]))
    seen = src.observe(observation(0.05, hidden, truth))
    assert "c" not in seen.keypoints and "d" in seen.keypoints
    assert all(np.all(np.isfinite(p)) for p in seen.keypoints.values())
    moved, truth2 = patch_frames(np.array([0.004, 0.0]))
    seen = src.observe(observation(0.1, moved, truth2))
    assert "c" in seen.keypoints
    assert np.linalg.norm(seen.keypoints["c"] - truth2["c"]) * PX < 1.5
    assert src.summary()["tracking"]["redetected"] >= 1


def test_frames_without_cameras_or_intrinsics_are_clear_errors() -> None:
    src = KltPerception()
    src.reset(TASK)
    frames, truth = patch_frames(np.zeros(2))
    with pytest.raises(GocError, match="needs camera frames"):
        src.observe(observation(0.0, {}, truth))
    del frames["cameras"]["top"]["intrinsic"]
    with pytest.raises(GocError, match="camera 'top' has no intrinsic"):
        src.observe(observation(0.0, frames, truth))
    frames, _ = patch_frames(np.zeros(2))
    frames["objects"] = {}
    with pytest.raises(GocError, match="no segmentation id for cloth 'patch'"):
        src.observe(observation(0.0, frames, truth))


def test_klt_is_a_registered_perception_source() -> None:
    assert isinstance(registry.create("perception", "klt"), KltPerception)


@pytest.mark.slow
def test_cloth_folding_with_klt_succeeds_and_the_folds_are_synchronised() -> None:
    world = KinematicWorld(cameras=True)
    planner = GocMpcPlanner(
        registry.create("waypoint", "sqp"),
        registry.create("timing", "varpro"),
        registry.create("horizon", "piqp"),
    )
    result = run_episode(world, KltPerception(), planner, load_task("cloth_folding"), 1, 30.0)
    m = result.metrics
    assert m["success"], m["reason"]
    gaps = m["world"]["sync_gap_s"]
    assert set(gaps) == {"fold1", "fold2"}
    assert all(0.0 <= g <= world.control_dt for g in gaps.values()), gaps
    assert m["perception"]["corner_error_mean_m"] < 0.01
    assert m["backtracks"] == 0

#!/usr/bin/env python3
"""Write ``tests/data/segmenter_frames.npz``: ManiSkill camera frames with known masks.

The segmenter conformance suite (``tests/test_segmenters.py``) runs every installed
segmenter on these frames and compares its masks with the simulator's segmentation. Three
scenes, two 256x256 cameras each, rendered by ManiSkill (SAPIEN, lit, shaded):

- ``stack``: block stacking at reset (red, green, blue cubes);
- ``pour``: pick-and-pour at reset (a red cup with blue drops, a green container with a
  handle);
- ``occluded``: block stacking mid-episode, a cube partly hidden by a Panda hand (between
  40 % and 85 % of the pixels it shows at reset).

Per scene and camera: ``rgb`` uint8, ``depth`` uint16 [mm], ``segmentation`` int16,
``intrinsic``, ``extrinsic``; per scene ``objects``: a JSON string ``{name: {id, half,
color}}``, and ``truth``: a JSON string of the world's keypoints [m]. Needs the ManiSkill
plugin; run ``.venv/bin/python tools/make_segmenter_frames.py``.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from goc_framework import registry
from goc_framework.experiments.episode import run_episode
from goc_framework.model.task_file import load_task

OUT = Path(__file__).resolve().parents[1] / "tests" / "data" / "segmenter_frames.npz"
log = logging.getLogger("make_segmenter_frames")


class CapturedError(Exception):
    """Stops the episode once the occluded frame is taken."""


def pack(scene: str, obs: Any, into: dict[str, np.ndarray]) -> None:
    """Add one scene's observation to ``into`` (module docstring's layout)."""
    frames = obs.frames
    for cam, data in frames["cameras"].items():
        into[f"{scene}/{cam}/rgb"] = np.asarray(data["rgb"], np.uint8)
        into[f"{scene}/{cam}/depth"] = np.round(np.asarray(data["depth"]) * 1000).astype(np.uint16)
        into[f"{scene}/{cam}/segmentation"] = np.asarray(data["segmentation"]).astype(np.int16)
        into[f"{scene}/{cam}/intrinsic"] = np.asarray(data["intrinsic"], float)
        into[f"{scene}/{cam}/extrinsic"] = np.asarray(data["extrinsic"], float)
    objects = {
        n: {"id": int(o["id"]), "half": np.asarray(o["half"]).tolist(), "color": list(o["color"])}
        for n, o in frames["objects"].items()
    }
    into[f"{scene}/objects"] = np.array(json.dumps(objects))
    truth = {k: np.asarray(v, float).tolist() for k, v in obs.keypoints.items()}
    into[f"{scene}/truth"] = np.array(json.dumps(truth))


def pixels(frames: dict[str, Any], object_id: int) -> int:
    """How many pixels of all cameras show ``object_id``."""
    return sum(int((c["segmentation"] == object_id).sum()) for c in frames["cameras"].values())


def occluded_frame(world: Any) -> Any:
    """A block-stacking frame with a cube 40-85 % visible (ground-truth episode, seed 1)."""
    task = load_task("block_stacking")
    full: dict[str, int] = {}
    found: list[Any] = []

    def look(_: Any, obs: Any) -> None:
        for name, info in obs.frames["objects"].items():
            count = pixels(obs.frames, int(info["id"]))
            full.setdefault(name, count)
            if obs.t > 1.0 and 0.4 * full[name] < count < 0.85 * full[name]:
                found.append(obs)
                raise CapturedError

    planner = registry.create(
        "planner",
        "goc_mpc",
        waypoint_solver=registry.create("waypoint", "sqp"),
        timing_solver=registry.create("timing", "varpro"),
        horizon_solver=registry.create("horizon", "piqp"),
    )
    perception = registry.create("perception", "ground_truth")
    try:
        run_episode(world, perception, planner, task, 1, 30.0, on_observation=look)
    except CapturedError:
        return found[0]
    raise RuntimeError("no partly occluded cube within 30 s")


def main() -> None:
    """Render the scenes and write :data:`OUT`."""
    logging.basicConfig(level=logging.INFO)
    out: dict[str, np.ndarray] = {}
    world = registry.create("env", "maniskill", cameras=True)
    try:
        pack("stack", world.reset(load_task("block_stacking"), 0), out)
        pack("occluded", occluded_frame(world), out)
    finally:
        world.close()
    world = registry.create("env", "maniskill", cameras=True)
    try:
        pack("pour", world.reset(load_task("pick_and_pour"), 0), out)
    finally:
        world.close()
    np.savez_compressed(OUT, **out)
    log.info("wrote %s (%d kB)", OUT, OUT.stat().st_size // 1024)


if __name__ == "__main__":
    main()

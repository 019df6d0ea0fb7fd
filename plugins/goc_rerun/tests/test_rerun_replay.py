"""``viz=rerun`` on a replay of the sample bag: the recorded camera frames with the planner's
estimates projected into them, one horizon per cycle, every event."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from goc_bag.samples import sample
from hydra import compose, initialize_config_dir
from rrd_read import Recording, run_outputs

from goc_framework.cli import CONF_DIR
from goc_framework.cli.hydra_configs import register_plugin_configs
from goc_framework.experiments.run import run_from_config

BAG = Path(sample("block_stacking.mcap"))
BACKGROUND, TABLE = 0, 1
"""Segmentation ids of no return and of the table in the recorded frames."""


@pytest.fixture(scope="module")
def replayed(tmp_path_factory) -> tuple[Path, Recording]:
    out = tmp_path_factory.mktemp("replay")
    register_plugin_configs([CONF_DIR])
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        cfg = compose("config", overrides=["perception=replay", f"replay.path={BAG}", "viz=rerun"])
    result = run_from_config(cfg, out)
    assert result.metrics["success"], result.metrics["reason"]
    return out, Recording(out / "run.rrd")


def test_cycles_events_and_images_of_the_replay(replayed) -> None:
    out, rec = replayed
    cycles, events = run_outputs(out)
    n = len(cycles)
    for entity in ("/plan/left/horizon", "/plan/right/horizon", "/planner/keypoints"):
        assert rec.rows[entity] == n, entity
    for image in ("rgb", "depth", "segmentation", "keypoints"):
        assert rec.rows[f"/cameras/front/{image}"] == n, image
    assert rec.rows["/events"] == len(events) > 0
    assert rec.seconds("/plan/left/horizon") == pytest.approx([float(c["t"]) for c in cycles])


def test_estimates_project_onto_their_objects_in_the_recorded_masks(replayed) -> None:
    _, rec = replayed
    fmt = rec.column("/cameras/front/segmentation", "SegmentationImage:format")
    buffers = rec.column("/cameras/front/segmentation", "SegmentationImage:buffer")
    points = rec.column("/cameras/front/keypoints", "Points2D:positions")
    labels = rec.column("/cameras/front/keypoints", "Points2D:labels")
    seen: dict[str, set[int]] = {}
    for i, (f, buf, uv, names) in enumerate(zip(fmt, buffers, points, labels, strict=True)):
        seg = np.frombuffer(bytes(buf[0]), np.uint16).reshape(f[0]["height"], f[0]["width"])
        ids = {k: int(seg[int(v), int(u)]) for (u, v), k in zip(uv, names, strict=True)}
        goal = ids.pop("goal")
        assert goal == TABLE or i > 0  # a fixed point on the table (later under a cube)
        # an estimate projects onto its own object (one id per object, never the table)
        assert len(set(ids.values())) == len(ids) and not {BACKGROUND, TABLE} & set(ids.values())
        for k, i in ids.items():
            seen.setdefault(k, set()).add(i)
    assert set(seen) == {"red", "green", "blue"}
    assert all(len(i) == 1 for i in seen.values()), seen  # always the same object's mask

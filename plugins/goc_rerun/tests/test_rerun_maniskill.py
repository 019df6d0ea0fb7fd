"""``viz=rerun`` in the ManiSkill world with cameras: images, poses and estimates per cycle."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from rrd_read import Recording, run_outputs

from goc_framework.cli import CONF_DIR
from goc_framework.cli.hydra_configs import register_plugin_configs
from goc_framework.experiments.run import run_from_config

pytest.importorskip("mani_skill", reason="mani-skill is installed by `make setup`")
pytestmark = pytest.mark.slow


def test_maniskill_run_with_cameras_is_recorded(tmp_path: Path) -> None:
    register_plugin_configs([CONF_DIR])
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        cfg = compose(
            "config",
            overrides=[
                "env=maniskill",
                "perception=rgbd",
                "max_time=2.5",
                "viz=rerun",
                "viz.images_every=2",
            ],
        )
    run_from_config(cfg, tmp_path)
    rec = Recording(tmp_path / "run.rrd")
    cycles, events = run_outputs(tmp_path)
    n = len(cycles)
    cams = sorted({p.split("/")[2] for p in rec.paths if p.startswith("/cameras/")})
    assert len(cams) >= 1
    for cam in cams:
        assert rec.rows[f"/cameras/{cam}/rgb"] == (n + 1) // 2  # every second cycle
        assert rec.rows[f"/cameras/{cam}/depth"] == rec.rows[f"/cameras/{cam}/segmentation"]
    for entity in ("/plan/left/horizon", "/plan/right/horizon", "/world/bodies"):
        assert rec.rows[entity] == n, entity
    assert rec.rows.get("/events", 0) == len(events)
    for k in ("red", "green", "blue"):  # seen by the cameras: estimates within 1 cm of truth
        # (an object hidden in a gripper has no estimate: no error that cycle)
        errors = np.asarray(rec.scalars(f"/perception/error/{k}"))
        ages = np.asarray(rec.scalars(f"/perception/age/{k}"))
        assert 0 < len(errors) == len(ages) <= n and np.all(errors < 0.01), k

"""`goc run` succeeds on block stacking for every combination of installed backends."""

from __future__ import annotations

import itertools
import json
from importlib.metadata import entry_points
from pathlib import Path

import pytest
from hydra import compose

from goc_framework.experiments.run import run_from_config

pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("hydra_configs")]


def names(group: str) -> list[str]:
    return sorted(ep.name for ep in entry_points(group=f"goc_framework.{group}_solvers"))


COMBOS = list(itertools.product(names("waypoint"), names("timing"), names("horizon")))


@pytest.mark.parametrize(
    ("waypoint", "timing", "horizon"), COMBOS, ids=["-".join(c) for c in COMBOS]
)
def test_block_stacking_with(waypoint, timing, horizon, tmp_path: Path) -> None:
    cfg = compose(
        "config",
        overrides=[
            "task=block_stacking",
            "env=kinematic",
            "seed=1",
            f"solver/waypoint={waypoint}",
            f"solver/timing={timing}",
            f"solver/horizon={horizon}",
        ],
    )
    run_from_config(cfg, out_dir=tmp_path)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["success"], metrics["reason"]
    assert sum(metrics["solver_failures"].values()) <= 2

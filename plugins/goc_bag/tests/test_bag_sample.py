"""The sample bags under tests/data/ (``make sample-bags``) replay with the recorded decisions."""

from __future__ import annotations

from pathlib import Path

import pytest
from goc_bag.decisions import decisions, same_decisions
from goc_bag.reader import Bag
from goc_bag.topics import Topics
from hydra import compose, initialize_config_dir

from goc_framework.cli import CONF_DIR
from goc_framework.cli.hydra_configs import register_plugin_configs
from goc_framework.experiments.run import run_from_config

DATA = Path(__file__).resolve().parents[3] / "tests" / "data"  # the repository's tests/data/
BAGS = sorted(DATA.glob("*.mcap"))


def replay_config(bag: Path, *overrides: str):
    register_plugin_configs([CONF_DIR])
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        return compose("config", overrides=["perception=replay", f"replay.path={bag}", *overrides])


def test_sample_bags_exist_and_are_small() -> None:
    assert {b.stem for b in BAGS} >= {"block_stacking", "pick_and_pour", "cloth_folding"}
    assert all(b.stat().st_size < 2_000_000 for b in BAGS)


@pytest.mark.slow
@pytest.mark.parametrize("bag", BAGS, ids=[b.stem for b in BAGS])
def test_sample_bag_replays_with_the_recorded_decisions(bag: Path, tmp_path: Path) -> None:
    cfg = replay_config(bag)
    recorded = Bag(bag, Topics(), [])
    meta, expected = recorded.meta, recorded.decisions()
    recorded.close()
    assert cfg.task == meta["task"] and cfg.seed == meta["seed"]  # taken from the bag
    assert cfg.perception.source == meta["perception"] and cfg.env.name == "replay"
    result = run_from_config(cfg, tmp_path)
    assert expected, "the bag holds the recorded run's decisions"
    assert same_decisions(expected, decisions(result.records)) == ""
    assert result.metrics["success"], result.metrics["reason"]
    assert (tmp_path / "metrics.json").exists() and (tmp_path / "cycles.csv").exists()

"""``cameras: null`` (the camera worlds' default) renders exactly when the perception needs it."""

from __future__ import annotations

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from goc_framework.cli import CONF_DIR
from goc_framework.cli.hydra_configs import register_plugin_configs
from goc_framework.experiments.run import build


def built(*overrides: str):
    register_plugin_configs([CONF_DIR])
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose("config", overrides=["env=kinematic", *overrides])
    GlobalHydra.instance().clear()
    return build(cfg)


@pytest.mark.parametrize(
    ("overrides", "cameras"),
    [
        ((), False),
        (("perception=rgbd",), True),
        (("perception=klt",), True),
        (("perception=degraded", "perception.source=rgbd"), True),
        (("perception=degraded",), False),
        (("perception=rgbd", "env.cameras=false"), False),  # an explicit choice stands
        (("env.cameras=true",), True),
    ],
)
def test_the_world_renders_when_the_perception_reads_frames(overrides, cameras) -> None:
    parts = built(*overrides)
    assert parts["world"].cameras is cameras
    obs = parts["world"].reset(parts["task"], 0)
    assert bool(obs.frames.get("cameras")) is cameras

"""Shared fixtures: solver backends from the registry, small hand-made tasks."""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hydra import initialize_config_dir  # noqa: E402
from hydra.core.global_hydra import GlobalHydra  # noqa: E402

from goc_framework import registry  # noqa: E402
from goc_framework.cli import CONF_DIR  # noqa: E402
from goc_framework.cli.hydra_configs import register_plugin_configs  # noqa: E402
from goc_framework.interfaces.world import Observation  # noqa: E402


@pytest.fixture(scope="module")
def hydra_configs():
    """Hydra initialised on ``conf/`` with the plugins' configs: ``compose`` works inside."""
    register_plugin_configs([CONF_DIR])
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        yield
    GlobalHydra.instance().clear()


@pytest.fixture
def solvers():
    """The default backend of each slot."""
    return (
        registry.create("waypoint", "slsqp"),
        registry.create("timing", "varpro"),
        registry.create("horizon", "piqp"),
    )


def observe(q, keypoints, t=0.0, qd=None, closed=None) -> Observation:
    q = np.atleast_2d(np.asarray(q, float))
    return Observation(
        t=t,
        q=q,
        qd=np.zeros_like(q) if qd is None else np.asarray(qd, float),
        gripper_closed=np.zeros(len(q), bool) if closed is None else np.asarray(closed),
        keypoints={k: np.asarray(v, float) for k, v in keypoints.items()},
    )


class Recording:
    """Wraps a world and keeps every observation (to test motion, not bookkeeping)."""

    def __init__(self, world):
        self.world = world
        self.observations = []

    def reset(self, task, seed):
        obs = self.world.reset(task, seed)
        self.observations = [obs]
        return obs

    def step(self, command):
        obs = self.world.step(command)
        self.observations.append(obs)
        return obs

    def __getattr__(self, name):
        return getattr(self.world, name)

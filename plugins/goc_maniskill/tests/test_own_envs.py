"""The shipped task files for ManiSkill's own envs: each loads, and one seed succeeds.

The envs, task files and step limits are ``tools/own_envs.py``'s table (``CASES``), which
also runs them from the cameras; here each runs once with ground-truth keypoints, seed 0,
and must succeed by the env's own ``evaluate()``. Every shipped task file without a
``scene`` (one that runs only in a world that brings its own) must be in that table.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest
import yaml

from goc_framework import load_task, registry
from goc_framework.experiments.episode import run_episode
from goc_framework.mpc.planner import GocMpcPlanner
from goc_framework.perception.sources import GroundTruth
from goc_framework.shipped import shipped_dir

pytestmark = pytest.mark.slow

TOOL = Path(__file__).resolve().parents[3] / "tools" / "own_envs.py"


def own_envs() -> ModuleType:
    """``tools/own_envs.py`` as a module."""
    spec = importlib.util.spec_from_file_location("own_envs", TOOL)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("own_envs", module)
    spec.loader.exec_module(module)
    return module


CASES = own_envs().CASES


def sceneless_tasks() -> set[str]:
    """Names of the shipped task files without a ``scene``."""
    out = set()
    for path in shipped_dir("tasks").glob("*.yaml"):
        doc = yaml.safe_load(path.read_text())
        if isinstance(doc, dict) and "scene" not in doc:
            out.add(path.stem)
    return out


def test_every_task_file_for_an_own_env_is_in_the_table() -> None:
    tasks = {c.task for c in CASES}
    assert sceneless_tasks() - tasks == set(), "add them to tools/own_envs.py CASES"
    assert tasks <= sceneless_tasks()


@pytest.mark.parametrize("case", CASES, ids=[c.task for c in CASES])
def test_the_task_file_loads_and_binds(case) -> None:
    task = load_task(case.task)
    bodies = {s.object for s in task.keypoints.values() if s.object is not None}
    assert set(dict(case.colors)) <= bodies
    world = registry.create("env", "maniskill", id=case.env, max_episode_steps=case.steps)
    try:
        world.reset(task, 0)
        assert set(world.binding.objects) == bodies
    finally:
        world.close()


@pytest.mark.parametrize("case", CASES, ids=[c.task for c in CASES])
def test_seed_0_succeeds_with_ground_truth(case) -> None:
    planner = GocMpcPlanner(
        registry.create("waypoint", "sqp"),
        registry.create("timing", "varpro"),
        registry.create("horizon", "piqp"),
    )
    world = registry.create("env", "maniskill", id=case.env, max_episode_steps=case.steps)
    try:
        task = load_task(case.task)
        result = run_episode(world, GroundTruth(), planner, task, 0, case.steps * 0.05 + 1)
    finally:
        world.close()
    assert result.metrics["success"], result.metrics["reason"]
    assert result.metrics["tracking_faults"] == 0

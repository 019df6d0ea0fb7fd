"""GoC-MPC and the ReKep-style baseline are measured on equal terms.

Both planners' episodes end when the last node completes, nobody returns home, the path
length is the grippers' observed travel over the whole episode, and both keep the same
gripper clearance: an agent that is done (GoC-MPC) or not acting (the baseline) moves out
of the way of another agent's waypoint instead of leaving its gripper next to it.
"""

from __future__ import annotations

import numpy as np
import pytest
from goc_test_helpers import Recording

from goc_framework import load_task, registry
from goc_framework.experiments.episode import run_episode
from goc_framework.perception.sources import GroundTruth

pytestmark = pytest.mark.slow

PLANNERS = ("goc_mpc", "rekep")
CLEARANCE = 0.08
"""The gripper clearance both planners keep by default [m]."""


def episode(planner: str, seed: int = 0, **options):
    world = Recording(registry.create("env", "kinematic"))
    plan = registry.create(
        "planner",
        planner,
        waypoint_solver=registry.create("waypoint", "sqp"),
        timing_solver=registry.create("timing", "varpro"),
        horizon_solver=registry.create("horizon", "piqp"),
        **options,
    )
    task = load_task("block_stacking")
    result = run_episode(world, GroundTruth(), plan, task, seed, 60.0, [])
    assert result.metrics["success"], result.metrics["reason"]
    positions = np.array([o.q[:, :3] for o in world.observations])  # (T, M, 3)
    return result, positions


@pytest.fixture(scope="module", params=PLANNERS)
def run(request):
    return (request.param, *episode(request.param))


def test_path_length_is_the_observed_travel_until_the_last_node(run) -> None:
    _, result, positions = run
    m = result.metrics
    travel = np.linalg.norm(np.diff(positions, axis=0), axis=2).sum()
    assert m["total_path_length_m"] == pytest.approx(travel)
    last = max(e["t"] for e in result.events if e["type"] == "progress")
    assert last < m["makespan_s"] <= last + 0.05 + 1e-9  # one control step after it


def test_nobody_returns_home(run) -> None:
    _, _, positions = run
    assert np.all(np.linalg.norm(positions[-1] - positions[0], axis=1) > 0.15)


def test_both_keep_the_gripper_clearance(run) -> None:
    _, _, positions = run
    gap = np.linalg.norm(positions[:, 0] - positions[:, 1], axis=1)
    assert gap.min() >= 0.9 * CLEARANCE


def test_without_clearance_the_baseline_stacks_onto_an_idle_gripper() -> None:
    _, positions = episode("rekep", clearance=0.0)
    gap = np.linalg.norm(positions[:, 0] - positions[:, 1], axis=1)
    assert gap.min() < 0.5 * CLEARANCE

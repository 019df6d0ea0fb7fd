"""Worlds raise planner margins; the episode lets a world settle before its verdict."""

from __future__ import annotations

import pytest

from goc_framework import load_task, registry
from goc_framework.errors import ConfigError
from goc_framework.experiments.episode import run_episode
from goc_framework.mpc.planner import GocMpcPlanner
from goc_framework.perception.sources import GroundTruth


def _planner(**options) -> GocMpcPlanner:
    return GocMpcPlanner(
        registry.create("waypoint", "slsqp"),
        registry.create("timing", "varpro"),
        registry.create("horizon", "piqp"),
        **options,
    )


def test_margins_only_raise_known_options() -> None:
    planner = _planner(min_distance=0.2, approach_height=0.0)
    planner.adopt_margins({"min_distance": 0.1, "approach_height": 0.06, "no_such_option": 9.0})
    assert planner.options.min_distance == 0.2  # never lowered
    assert planner.options.approach_height == 0.06
    assert not hasattr(planner.options, "no_such_option")


def test_tightening_margins_only_lower() -> None:
    planner = _planner(plan_tol_scale=0.5)
    planner.adopt_margins({"plan_tol_scale": 0.8})
    assert planner.options.plan_tol_scale == 0.5  # a looser world margin is ignored
    planner.adopt_margins({"plan_tol_scale": 0.2})
    assert planner.options.plan_tol_scale == 0.2


def test_rekep_adopts_the_planning_tolerance_too() -> None:
    rekep = registry.create(
        "planner",
        "rekep",
        waypoint_solver=registry.create("waypoint", "slsqp"),
        timing_solver=registry.create("timing", "varpro"),
        horizon_solver=registry.create("horizon", "piqp"),
    )
    rekep.adopt_margins({"plan_tol_scale": 0.2, "clearance": 0.25})
    assert rekep.options.plan_tol_scale == 0.2 and rekep.options.clearance == 0.25


class _SettlingWorld:
    """The kinematic world, recording settle() calls and offering margins."""

    def __init__(self) -> None:
        self.world = registry.create("env", "kinematic")
        self.settled = 0
        self.margins = {"approach_height": 0.03}
        self.episode_over = False

    def settle(self) -> None:
        self.settled += 1

    def __getattr__(self, name):
        return getattr(self.world, name)


def test_episode_adopts_margins_and_settles_once_when_done() -> None:
    world = _SettlingWorld()
    planner = _planner()
    result = run_episode(world, GroundTruth(), planner, load_task("block_stacking"), 0, 40.0)
    assert result.metrics["success"], result.metrics["reason"]
    assert planner.options.approach_height == 0.03
    assert world.settled == 1


def test_kinematic_world_cannot_record_video(tmp_path) -> None:
    with pytest.raises(ConfigError, match="video"):
        registry.create("env", "kinematic").enable_video(tmp_path)

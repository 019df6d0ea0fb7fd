"""The default goal of a task file: where each released keypoint ends up (its last release)."""

from __future__ import annotations

from pathlib import Path

import pytest

from goc_framework import load_task, registry
from goc_framework.experiments.episode import run_episode
from goc_framework.model.task_file import builtin_task_dir
from goc_framework.mpc.planner import GocMpcPlanner
from goc_framework.perception.sources import GroundTruth

TASKS = Path(__file__).parent / "data" / "tasks"


def goal_targets(task) -> set[tuple[str, str]]:
    return {(c.keypoint_name, c.target) for c in task.goal}


def test_relay_goal_is_the_final_drop_only() -> None:
    task = load_task(TASKS / "relay.yaml")
    assert goal_targets(task) == {("parcel", "goal")}  # not ("parcel", "mid"): a hand-over spot


def test_swap_goal_leaves_out_the_buffer() -> None:
    task = load_task(TASKS / "swap.yaml")
    assert goal_targets(task) == {("blue", "spot_a"), ("red", "spot_b")}


def test_an_object_released_once_keeps_every_release_in_the_goal() -> None:
    task = load_task("block_stacking")
    released = {
        c.keypoint_name
        for n in task.nodes.values()
        if n.gripper == "open"
        for c in n.constraints
        if not c.uses_agents()
    }
    assert {c.keypoint_name for c in task.goal} == released == {"red", "green", "blue"}


@pytest.mark.parametrize("path", sorted(builtin_task_dir().glob("*.yaml")), ids=lambda p: p.stem)
def test_shipped_tasks_release_each_keypoint_once_or_name_their_goal(path: Path) -> None:
    # so the default goal of every shipped task is every release's constraints, as before
    raw = path.read_text()
    task = load_task(path)
    releases = [
        c.keypoints()[0]
        for n in task.nodes.values()
        for c in n.constraints
        if c.type_name == "release"
    ]
    assert len(releases) == len(set(releases)) or "\ngoal:" in raw


@pytest.mark.slow
@pytest.mark.parametrize("name", ["relay", "swap"])
@pytest.mark.parametrize("seed", [0, 1])
def test_relay_and_swap_succeed(name: str, seed: int) -> None:
    task = load_task(TASKS / f"{name}.yaml")
    world = registry.create("env", "kinematic")
    planner = GocMpcPlanner(
        registry.create("waypoint", "sqp"),
        registry.create("timing", "varpro"),
        registry.create("horizon", "piqp"),
    )
    result = run_episode(world, GroundTruth(), planner, task, seed=seed, max_time=60.0)
    assert result.metrics["success"], result.metrics["reason"]
    done = [e["node"] for e in result.events if e["type"] == "progress"]
    assert set(done) == set(task.nodes)  # every node completed, the goal judged at the end

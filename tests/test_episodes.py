"""Whole episodes in the kinematic world: success judged by the world, disturbances, failures."""

from __future__ import annotations

import numpy as np
import pytest
from goc_test_helpers import Recording

from goc_framework import load_task, registry
from goc_framework.experiments.episode import Disturbance, run_episode
from goc_framework.mpc.planner import GocMpcPlanner
from goc_framework.perception.sources import GroundTruth
from goc_framework.planning.slots import WaypointSolver

pytestmark = pytest.mark.slow


def episode(seed=0, disturbance=None, waypoint=None, task="block_stacking", max_time=40.0):
    world = Recording(registry.create("env", "kinematic"))
    planner = GocMpcPlanner(
        waypoint or registry.create("waypoint", "slsqp"),
        registry.create("timing", "varpro"),
        registry.create("horizon", "piqp"),
    )
    result = run_episode(
        world,
        GroundTruth(),
        planner,
        load_task(task),
        seed,
        max_time,
        [disturbance] if disturbance else [],
    )
    return result, world


@pytest.mark.parametrize("seed", range(10))
def test_block_stacking_succeeds(seed) -> None:
    result, world = episode(seed)
    m = result.metrics
    assert m["success"], m["reason"]
    assert world.evaluate().success
    assert m["backtracks"] == 0
    assert m["total_path_length_m"] > 0.5


def test_pickups_happen_in_parallel() -> None:
    result, world = episode(0)
    first_place = min(
        e["t"] for e in result.events if e["type"] == "progress" and e["node"].startswith("place")
    )
    obs = [o for o in world.observations if o.t < first_place]
    speeds = np.array([np.linalg.norm(o.qd[:, :3], axis=1) for o in obs])  # (T, M)
    both = np.all(speeds > 0.05, axis=1)
    assert both.sum() >= 10, "both agents should move at the same time before the first placement"
    grasps = {
        e["node"]: e["agents"]
        for e in result.events
        if e["type"] == "progress" and e["node"].startswith("grasp")
    }
    first_two = sorted(
        grasps, key=lambda n: next(e["t"] for e in result.events if e.get("node") == n)
    )[:2]
    assert {grasps[n][0] for n in first_two} == {0, 1}, "each agent picks up a block first"


@pytest.mark.parametrize("seed", range(3))
def test_knock_out_recovers_by_backtracking_only_the_disturbed_agent(seed) -> None:
    dist = Disturbance(kind="knock_out", after_node="grasp", delay=0.5)
    result, _ = episode(seed, dist)
    m = result.metrics
    assert m["success"], m["reason"]
    assert m["backtracks"] >= 1
    knocks = [e for e in result.events if e.get("kind") == "knock_out"]
    assert len(knocks) == 1 and knocks[0]["applied"]
    task = load_task("block_stacking")
    disturbed = task.agent_index[knocks[0]["agent"]]
    backtracks = [e for e in result.events if e["type"] == "backtrack"]
    assert all(e["agents"] == [disturbed] for e in backtracks)
    assert all(e["node"] == f"grasp_{knocks[0]['object']}" for e in backtracks)
    # nodes the other agent completed before the knock stay completed
    t_knock = knocks[0]["t"]
    done_other = [
        e["node"]
        for e in result.events
        if e["type"] == "progress" and e["t"] < t_knock and disturbed not in e["agents"]
    ]
    assert not {e["node"] for e in backtracks} & set(done_other)


def test_object_pushed_out_of_reach_ends_infeasible_with_reason() -> None:
    dist = Disturbance(
        kind="move_object", at_time=0.5, params={"object": "blue", "position": [2.5, 0.0, 0.02]}
    )
    result, _ = episode(0, dist, max_time=30.0)
    m = result.metrics
    assert m["success"] is False
    assert m["planner_status"] == "infeasible"
    assert "no feasible assignment" in m["reason"]
    assert m["solver_failures"]["waypoint"] >= 1


class FlakyWaypoints(WaypointSolver):
    """Reports failure for solves 40-43 (fault injection), else delegates."""

    name = "flaky"

    def __init__(self, inner):
        self.inner = inner
        self.calls = 0

    def solve(self, problem, w0):
        sol = self.inner.solve(problem, w0)
        self.calls += 1
        if 40 <= self.calls < 44:
            sol.success = False
        return sol


def test_solver_failure_keeps_previous_plan_and_is_counted() -> None:
    result, _ = episode(0, waypoint=FlakyWaypoints(registry.create("waypoint", "slsqp")))
    m = result.metrics
    assert m["success"], m["reason"]
    assert m["solver_failures"]["waypoint"] >= 1
    failed = [r for r in result.records if "waypoint" in r.failures]
    assert all(r.times.get("horizon") is not None for r in failed), "a failed cycle still commands"


@pytest.mark.parametrize("seed", range(3))
def test_pick_and_pour_meets_synchronised_and_tilted(seed) -> None:
    result, world = episode(seed, task="pick_and_pour")
    m = result.metrics
    assert m["success"], m["reason"]
    done = {e["node"]: e for e in result.events if e["type"] == "progress"}
    assert sorted(done["meet"]["agents"]) == [0, 1]  # both arrive together
    assert done["pour"]["agents"] == [0] and done["wait"]["t"] >= done["upright"]["t"]
    at = {v: next(o for o in world.observations if o.t >= done[v]["t"] - 1e-9) for v in done}
    for v in ("meet", "pour", "upright"):
        cup, container = at[v].keypoints["cup"], at[v].keypoints["container"]
        # the cup 13 cm over the container, 2 cm back from where its mouth turns
        tol = 0.011 if v == "meet" else 0.021  # the tilted cup swings about the fingers
        np.testing.assert_allclose(cup - container, [-0.02, 0.0, 0.13], atol=tol)
    assert at["pour"].q[0, 3] >= 2.1 - 0.2 - 1e-9  # tilted by the pouring agent ...
    assert abs(at["meet"].q[0, 3]) <= 0.15 and abs(at["upright"].q[0, 3]) <= 0.15
    # ... while the container stays where they met, held by the other agent
    moved = at["upright"].keypoints["container"] - at["meet"].keypoints["container"]
    assert np.linalg.norm(moved) <= 0.02


def test_the_episode_loop_runs_on_a_frozen_heap_and_unfreezes_it():
    import gc

    from goc_framework.experiments.episode import frozen_heap

    gc.unfreeze()
    with frozen_heap():
        assert gc.get_freeze_count() > 0  # the objects that existed are out of collections
    assert gc.get_freeze_count() == 0
    with pytest.raises(RuntimeError), frozen_heap():
        raise RuntimeError("an episode that fails")
    assert gc.get_freeze_count() == 0

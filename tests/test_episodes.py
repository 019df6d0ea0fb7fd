"""Whole episodes in the kinematic world: success judged by the world, disturbances, failures."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from goc_test_helpers import Recording, least_path_length, travelled

from goc_framework import load_task, registry
from goc_framework.experiments.episode import Disturbance, run_episode
from goc_framework.interfaces.planner import CycleOutput, CycleRecord
from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import TaskGraph
from goc_framework.mpc.planner import GocMpcPlanner
from goc_framework.perception.sources import GroundTruth
from goc_framework.planning.assignment.search import Candidate
from goc_framework.planning.problems.waypoint import WaypointProblem, WaypointSolution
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
    # the metric sums the grippers' steps, and they at least reached every node's point
    assert m["total_path_length_m"] == pytest.approx(travelled(world.observations), rel=1e-12)
    task = load_task("block_stacking")
    assert m["total_path_length_m"] >= least_path_length(task, world.observations[0], result.events)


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
    # the cube's new spot is out of both arms' reach: said at once, naming the node and arms
    assert "node 'grasp_blue'" in m["reason"] and "outside" in m["reason"]
    assert "left" in m["reason"] and "right" in m["reason"]
    infeasible = [e for e in result.events if e["type"] == "infeasible"]
    assert len(infeasible) == 1 and infeasible[0]["node"] == "grasp_blue"
    assert infeasible[0]["t"] - 0.5 < 0.2  # the cycle after the push, not after the patience


FAILING = range(40, 44)
"""The cycles in which every waypoint solve fails (fault injection): four in a row, in the
middle of the block-stacking episode of seed 0, where no node progresses."""


class FlakyWaypoints(WaypointSolver):
    """Fails every solve made in the cycles ``failing`` (fault injection), else delegates.

    Args:
        inner: The backend that solves outside the failing cycles.
        cycle: The index of the cycle being planned (read at every solve).
        failing: The cycles whose solves fail.
        iterate: The failed solve's ``w`` from its start ``w0`` (where the solver stopped).
    """

    name = "flaky"

    def __init__(
        self,
        inner: WaypointSolver,
        cycle: Callable[[], int],
        failing: range,
        iterate: Callable[[np.ndarray], np.ndarray],
    ) -> None:
        self.inner, self.cycle, self.failing, self.iterate = inner, cycle, failing, iterate
        self.failed = 0

    def solve(self, problem: WaypointProblem, w0: np.ndarray) -> WaypointSolution:
        if self.cycle() not in self.failing:
            return self.inner.solve(problem, w0)
        self.failed += 1
        w = self.iterate(np.array(w0, dtype=float))
        return WaypointSolution(False, w, float("inf"), float("inf"))


class PlanLog(GocMpcPlanner):
    """GoC-MPC that logs, per cycle, the plan it used: the waypoints its timing stage got.

    ``plans[i]`` is ``None`` for a cycle that timed nothing (done, or no plan at all).
    """

    def reset(self, task: TaskGraph, obs: Observation) -> None:
        super().reset(task, obs)
        self.plans: list[list[np.ndarray] | None] = []
        assert self.mpc is not None
        solve_timing = self.mpc._solve_timing

        def logged(obs: Observation, cand: Candidate) -> Any:
            assert cand.solution is not None
            self.plans[-1] = [w.copy() for w in cand.problem.waypoints(cand.solution.w)]
            return solve_timing(obs, cand)

        self.mpc._solve_timing = logged  # type: ignore[method-assign]

    def step(self, obs: Observation) -> CycleOutput:
        self.plans.append(None)
        return super().step(obs)


def failing_episode(
    iterate: Callable[[np.ndarray], np.ndarray],
) -> tuple[dict[str, Any], list[CycleRecord], list[list[np.ndarray] | None], FlakyWaypoints]:
    """Block stacking (seed 0) whose waypoint solves all fail in the cycles :data:`FAILING`.

    Args:
        iterate: What a failed solve returns as ``w``, from its start ``w0``.

    Returns:
        The metrics, the cycle records, the plan each cycle used, and the flaky backend.
    """
    world = Recording(registry.create("env", "kinematic"))
    flaky = FlakyWaypoints(
        registry.create("waypoint", "slsqp"),
        lambda: len(world.observations) - 1,  # reset's observation, then one per cycle
        FAILING,
        iterate,
    )
    planner = PlanLog(
        flaky, registry.create("timing", "varpro"), registry.create("horizon", "piqp")
    )
    result = run_episode(world, GroundTruth(), planner, load_task("block_stacking"), 0, 40.0)
    records = result.records
    # R must not change from the cycle before the window to its end: the plan that cycle
    # made is the one every failed cycle can keep
    assert not [r.events for r in records[FAILING[0] - 1 : FAILING[-1]] if r.events]
    return result.metrics, records, planner.plans, flaky


def assert_previous_plans_kept(plans: list[list[np.ndarray] | None]) -> None:
    """Every failed cycle used exactly the plan of the cycle before it."""
    for i in FAILING:
        before, used = plans[i - 1], plans[i]
        assert before is not None and used is not None, f"cycle {i}: no plan"
        for j, (w_before, w_used) in enumerate(zip(before, used, strict=True)):
            np.testing.assert_array_equal(w_used, w_before, err_msg=f"cycle {i}, agent {j}")


def test_solver_failure_keeps_previous_plan_and_is_counted() -> None:
    # a failed solve stops where it started (w0: the warm start, or the heuristic guess of a
    # fresh candidate): a failed cycle that re-planned would use the guess
    metrics, records, plans, flaky = failing_episode(lambda w0: w0)
    assert metrics["success"], metrics["reason"]
    assert flaky.failed >= len(FAILING)  # each failing cycle solved at least once
    failed = [i for i, r in enumerate(records) if "waypoint" in r.failures]
    assert failed == list(FAILING)
    assert metrics["solver_failures"]["waypoint"] == len(FAILING)
    assert all(records[i].times.get("horizon") is not None for i in FAILING), "still commands"
    assert_previous_plans_kept(plans)


def test_a_failed_warm_resolve_keeps_previous_plan() -> None:
    # a failed solve that wandered off (5 cm from where it started)
    _, _, plans, _ = failing_episode(lambda w0: w0 + 0.05)
    assert_previous_plans_kept(plans)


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

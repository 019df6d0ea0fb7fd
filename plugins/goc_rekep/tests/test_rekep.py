"""The ReKep-style baseline (``planner=rekep``): stages, its subproblems, whole episodes."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from goc_rekep import path as paths
from goc_rekep.optimize import SolveOptions, solve
from goc_rekep.planner import RekepPlanner
from goc_rekep.stages import linearise, static_assignment
from goc_rekep.subgoal import build_subgoal_problem, search_box
from goc_test_helpers import Recording, least_path_length, travelled

from goc_framework import load_task, registry
from goc_framework.errors import ConfigError
from goc_framework.experiments.episode import Disturbance, run_episode
from goc_framework.mpc.options import CycleOptions
from goc_framework.perception.sources import GroundTruth
from goc_framework.planning.problems.waypoint import WaypointOptions

MOVING = 0.05
"""An agent moves when its speed exceeds this [m/s]."""


def first_observation(seed=0):
    world = registry.create("env", "kinematic")
    task = load_task("block_stacking")
    return task, world.reset(task, seed)


def episode(seed=0, disturbance=None, max_time=120.0, **options):
    world = Recording(registry.create("env", "kinematic"))
    planner = registry.create(
        "planner",
        "rekep",
        waypoint_solver=registry.create("waypoint", "slsqp"),
        timing_solver=registry.create("timing", "varpro"),
        horizon_solver=registry.create("horizon", "piqp"),
        **options,
    )
    result = run_episode(
        world,
        GroundTruth(),
        planner,
        load_task("block_stacking"),
        seed,
        max_time,
        [disturbance] if disturbance else [],
    )
    return result, world


# -- stages ----------------------------------------------------------------------------------
def test_static_assignment_sends_each_side_block_to_the_near_agent() -> None:
    task, obs = first_observation()
    assign = static_assignment(task, obs.q, obs.keypoints)
    assert assign[task.subtask_index["move_red"]] == task.agent_index["left"]
    assert assign[task.subtask_index["move_green"]] == task.agent_index["right"]


@pytest.mark.parametrize("seed", range(3))
def test_linearisation_is_one_topological_sequence_holding_one_object_at_a_time(seed) -> None:
    task, obs = first_observation(seed)
    assign = static_assignment(task, obs.q, obs.keypoints)
    stages = linearise(task, assign)
    order = [s.node for s in stages]
    assert sorted(order) == sorted(task.nodes)
    for e in task.edges:
        assert order.index(e.source) < order.index(e.target)
    holding = dict.fromkeys(range(task.num_agents), 0)
    for s in stages:
        gripper = task.nodes[s.node].gripper
        (j,) = s.agents
        holding[j] += {"close": 1, "open": -1, None: 0}[gripper]
        assert holding[j] in (0, 1), f"agent {j} holds two objects at {s.node}"
    # a hold edge constrains every stage after its grasp up to its release
    for s in stages:
        spanned = {(e.source, e.target) for e in s.path_edges}
        for e in task.edges:
            inside = order.index(e.source) < s.index <= order.index(e.target)
            assert ((e.source, e.target) in spanned) == inside


# -- subproblems -----------------------------------------------------------------------------
def test_subgoal_from_scratch_reaches_the_grasp_keypoint() -> None:
    task, obs = first_observation()
    assign = static_assignment(task, obs.q, obs.keypoints)
    stage = linearise(task, assign)[0]
    prob = build_subgoal_problem(task, stage, assign, obs.q, obs.keypoints, {}, WaypointOptions())
    box = search_box(task, prob, obs.q, obs.keypoints)
    assert np.all(np.isfinite(box[0])) and np.all(np.isfinite(box[1]))
    res = solve(prob, prob.w_guess, box, np.random.default_rng(0), SolveOptions(), True)
    assert res.success and res.evaluations > 0
    keypoint = task.nodes[stage.node].constraints[0].keypoint_name
    assert np.allclose(res.x[:3], obs.keypoints[keypoint], atol=0.011)


def test_path_problem_derivatives_match_finite_differences() -> None:
    task, obs = first_observation()
    assign = static_assignment(task, obs.q, obs.keypoints)
    stages = linearise(task, assign)
    place = next(s for s in stages if s.node == "place_red")
    (j,) = place.agents
    q = np.array(obs.q, float)
    q[j, :3] = obs.keypoints["red"]
    goal = np.array([[0.0, 0.0, 0.02, 0.1]])
    prob = paths.build_path_problem(
        task,
        place,
        assign,
        q,
        goal,
        obs.keypoints,
        {"red": np.zeros(3)},
        {"red": j},
        3,
        np.array([1.0, 1.0, 1.0, 0.1]),
        1.0,
        0.0,
    )
    # per point: the held red block's hold row and the reach sphere (the other agent's hold
    # rows do not depend on this path and are left out)
    assert prob.constraints(np.zeros(prob.n)).size == 3 * 2
    x = np.random.default_rng(1).normal(0.0, 0.2, prob.n)
    eps = 1e-6
    fd = np.array(
        [
            (prob.objective(x + eps * e) - prob.objective(x - eps * e)) / (2 * eps)
            for e in np.eye(prob.n)
        ]
    )
    assert np.allclose(prob.gradient(x), fd, atol=1e-5)
    fdj = np.array(
        [
            (prob.constraints(x + eps * e) - prob.constraints(x - eps * e)) / (2 * eps)
            for e in np.eye(prob.n)
        ]
    ).T
    assert np.allclose(prob.jacobian(x), fdj, atol=1e-5)
    # the held keypoint moves with the gripper: its hold rows are satisfied everywhere
    held = [t for t in prob.terms if t.label.startswith("grasp_red->place_red")]
    assert len(held) == 3
    assert all(t.constraint.value(t.z(x)).max() <= 0 for t in held)


def test_trapezoid_stops_at_the_end_within_speed_and_acceleration() -> None:
    t = np.arange(0.0, 3.0, 0.01)
    for length, v0 in [(0.6, 0.0), (0.6, 0.4), (0.05, 0.0), (0.01, 0.5)]:
        s = paths.trapezoid(length, v0, 0.5, 2.5, t)
        v = np.diff(s) / 0.01
        assert s[-1] == pytest.approx(length)
        assert np.all(v >= -1e-9) and v.max() <= max(0.5, v0) + 1e-6
        if v0 == 0.0:
            assert np.abs(np.diff(v) / 0.01).max() <= 2.5 + 1e-6


def test_config_defaults_leave_out_the_solver_slots_and_options_are_checked() -> None:
    cfg = RekepPlanner.default_config()
    assert not {"waypoint_solver", "timing_solver", "horizon_solver"} & set(cfg)
    assert cfg["replan_every"] == 5 and cfg["backtrack_threshold"] == pytest.approx(0.10)
    assert cfg["v_max"] == [0.5, 0.5, 0.5, 1.5]
    with pytest.raises(ConfigError, match="replan_every"):
        RekepPlanner(replan_every=0)
    with pytest.raises(ConfigError, match="v_max"):
        RekepPlanner(v_max=[0.5, 0.5])
    with pytest.raises(ConfigError, match="clearance"):
        RekepPlanner(clearance=-0.1)


def test_clearance_matches_goc_mpc_and_follows_the_world() -> None:
    planner = RekepPlanner()
    assert planner.options.clearance == CycleOptions().clearance
    planner.adopt_margins({"min_distance": 0.12})
    assert planner.options.clearance == pytest.approx(0.12)
    planner.adopt_margins({"clearance": 0.05})
    assert planner.options.clearance == pytest.approx(0.12)


def test_approach_height_follows_the_world_and_adds_vertical_segments() -> None:
    planner = RekepPlanner()
    line = np.array([[0.0, 0.0, 0.2, 0.0], [0.1, 0.0, 0.15, 0.0], [0.3, 0.1, 0.02, 0.0]])
    assert planner._vertical(0, line, line[-1]) is line  # h = 0: unchanged
    planner.adopt_margins({"approach_height": 0.06})
    assert planner.options.approach_height == pytest.approx(0.06)
    planner.last_gripper = {}
    out = planner._vertical(0, line, line[-1])  # to a grasp: through the point above it
    np.testing.assert_allclose(out[-2], line[-1] + [0.0, 0.0, 0.06, 0.0])
    np.testing.assert_allclose(out[[0, 1, -1]], line)
    released = np.array([0.3, 0.1, 0.02, 0.0])
    lift = np.array([0.0, 0.0, 0.06, 0.0])
    planner.last_gripper = {0: released}  # just released there: straight up first
    away = np.array([[0.3, 0.1, 0.02, 0.0], [0.0, 0.0, 0.2, 0.0]])
    out = planner._vertical(0, away, None)
    np.testing.assert_allclose(out[1], released + lift)
    assert len(out) == 3
    above = np.array([[0.3, 0.1, 0.05, 0.0], [0.3, 0.1, 0.02, 0.0]])  # already descending
    planner.last_gripper = {}
    assert len(planner._vertical(0, above, above[-1])) == 2


def test_an_arm_low_beside_its_grasp_rises_before_moving_sideways() -> None:
    """Nudged out of its descent (or its cube pushed 3 cm), the arm goes up, over, down."""
    planner = RekepPlanner()
    planner.adopt_margins({"approach_height": 0.06})
    planner.last_gripper = {}
    cube = np.array([0.3, 0.1, 0.02, 0.0])
    beside = np.array([0.33, 0.1, 0.03, 0.0])  # 3 cm off the column, below the approach
    out = planner._vertical(0, np.vstack([beside, cube]), cube)
    np.testing.assert_allclose(out[1], [0.33, 0.1, 0.08, 0.0])  # straight up first
    np.testing.assert_allclose(out[2], cube + np.array([0.0, 0.0, 0.06, 0.0]))  # over the cube
    start, end = planner._path_ends(0, beside, cube, grip=True)
    np.testing.assert_allclose(start, out[1])
    np.testing.assert_allclose(end, out[2])
    # far from the cube, or already above the approach height: no lift
    far = np.array([0.1, 0.1, 0.03, 0.0])
    assert len(planner._vertical(0, np.vstack([far, cube]), cube)) == 3
    high = np.array([0.33, 0.1, 0.1, 0.0])
    assert len(planner._vertical(0, np.vstack([high, cube]), cube)) == 3
    # on the way to a point that is no grasp, nothing changes
    assert len(planner._vertical(0, np.vstack([beside, cube]), None)) == 2


def test_an_arm_that_entered_its_column_is_not_sent_back_up_by_ringing() -> None:
    planner = RekepPlanner()
    planner.adopt_margins({"approach_height": 0.06})
    planner.last_gripper = {}
    cube = np.array([0.3, 0.1, 0.02, 0.0])
    swung = np.array([0.32, 0.1, 0.05, 0.0])  # 2 cm out of the 1.5 cm column, low
    assert len(planner._vertical(0, np.vstack([swung, cube]), cube)) == 4  # up, over, down
    inside = np.array([0.305, 0.1, 0.06, 0.0])
    assert len(planner._vertical(0, np.vstack([inside, cube]), cube)) == 2  # descending
    assert len(planner._vertical(0, np.vstack([swung, cube]), cube)) == 4  # nothing noted
    planner._note_column(0, inside, cube)  # a re-plan from inside the column
    # the same swing after it has been inside: still descending, straight on
    assert len(planner._vertical(0, np.vstack([swung, cube]), cube)) == 2
    start, end = planner._path_ends(0, swung, cube, grip=True)
    np.testing.assert_allclose([start, end], [swung, cube])
    # another subgoal 4 cm on: its column was never entered
    other = cube + np.array([0.04, 0.0, 0.0, 0.0])
    shifted = swung + np.array([0.06, 0.0, 0.0, 0.0])
    assert len(planner._vertical(0, np.vstack([shifted, other]), other)) == 4


# -- episodes --------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("seed", range(3))
def test_block_stacking_succeeds_with_strictly_sequential_stages(seed) -> None:
    result, world = episode(seed)
    m = result.metrics
    assert m["success"], m["reason"]
    assert world.evaluate().success
    assert m["backtracks"] == 0
    progressed = [e["node"] for e in result.events if e["type"] == "progress"]
    assert sorted(progressed) == sorted(load_task("block_stacking").nodes)
    # the metric sums the grippers' steps, and they at least reached every node's point
    assert m["total_path_length_m"] == pytest.approx(travelled(world.observations), rel=1e-12)
    task = load_task("block_stacking")
    assert m["total_path_length_m"] >= least_path_length(task, world.observations[0], result.events)
    speeds = np.array([np.linalg.norm(o.qd[:, :3], axis=1) for o in world.observations])
    both = np.all(speeds > MOVING, axis=1)
    assert both.sum() == 0, f"two agents moved at once in {both.sum()} cycles"
    assert np.any(speeds > MOVING, axis=0).all(), "both agents take part"
    replans = [r for r in result.records if "waypoint" in r.times]
    assert 0 < len(replans) < len(result.records)


@pytest.mark.slow
def test_knock_out_backtracks_the_whole_sequence_and_still_succeeds() -> None:
    dist = Disturbance(kind="knock_out", after_node="grasp", delay=0.5)
    result, _ = episode(0, dist)
    m = result.metrics
    assert m["success"], m["reason"]
    assert m["backtracks"] >= 1
    knocks = [e for e in result.events if e.get("kind") == "knock_out"]
    assert len(knocks) == 1 and knocks[0]["applied"]
    i_back = next(i for i, e in enumerate(result.events) if e["type"] == "backtrack")
    back = result.events[i_back]
    assert back["node"] == f"grasp_{knocks[0]['object']}"
    # every stage from the grasp on is redone: its node progresses again after the backtrack
    again = [e["node"] for e in result.events[i_back:] if e["type"] == "progress"]
    assert again[0] == back["node"]
    assert sorted(set(again)) == sorted(load_task("block_stacking").nodes)


@pytest.mark.slow
def test_goc_run_planner_rekep_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "run"
    env = dict(os.environ, HYDRA_FULL_ERROR="0")
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "goc_framework.cli",
            "run",
            "planner=rekep",
            "planner.replan_every=4",
            "task=block_stacking",
            "seed=1",
            f"hydra.run.dir={out}",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["success"] is True, metrics["reason"]
    assert metrics["planner_status"] == "done"
    # the per-slot statistics are those of the cycles' own times, as cycles.csv lists them
    with (out / "cycles.csv").open(newline="") as f:
        cycles = list(csv.DictReader(f))
    assert len(cycles) == metrics["cycles"]
    for slot in ("waypoint", "timing", "horizon"):
        times = [float(c[f"{slot}_s"]) for c in cycles if c[f"{slot}_s"]]
        stats = metrics["subproblems"][slot]
        assert stats["max_s"] == (max(times) if times else 0.0)
        assert stats["avg_s"] == pytest.approx(float(np.mean(times)) if times else 0.0)
    replans = [c for c in cycles if c["waypoint_s"]]
    assert 0 < len(replans) < len(cycles)  # re-plans every 4 steps, not every cycle


# --- following the path on a lagging arm -------------------------------------------------
def _l_path() -> paths.Trajectory:
    """Across at 10 cm height to an approach point, then straight down to the subgoal."""
    line = np.array([[0.0, 0.0, 0.1, 0.0], [0.1, 0.0, 0.1, 0.0], [0.1, 0.0, 0.0, 0.0]])
    return paths.Trajectory(0.0, (0,), [line], np.zeros(1), 0.5, 2.5, np.ones(4))


def test_the_command_waits_for_a_lagging_arm_instead_of_cutting_the_corner() -> None:
    """By the clock the schedule is on its way down; the arm is only halfway across."""
    traj = _l_path()
    ts = 0.4 + 0.05 * np.arange(1, 11)
    by_clock = traj.sample(0, ts)
    assert by_clock[0, 2] < 0.1 - 1e-6  # the schedule alone is already descending
    lagging = np.array([0.05, 0.0, 0.1, 0.0])
    cmd = traj.follow(0, lagging, ts)
    # every sample on the polyline, at most one cruise step per sample ahead of the arm
    arcs = np.where(cmd[:, 2] >= 0.1 - 1e-9, cmd[:, 0], 0.1 + (0.1 - cmd[:, 2]))
    on_line = np.where(cmd[:, 2] >= 0.1 - 1e-9, 0.0, np.abs(cmd[:, 0] - 0.1))
    np.testing.assert_allclose(on_line, 0.0, atol=1e-9)
    np.testing.assert_allclose(arcs[:2], [0.075, 0.1], atol=1e-3)
    assert np.all(np.diff(arcs) <= 0.025 + 1e-6)
    # no sample leaves the corner's column below the approach height
    assert np.all((cmd[:, 2] >= 0.1 - 1e-9) | (np.abs(cmd[:, 0] - 0.1) < 1e-9))


def test_progress_only_searches_forward_and_ignores_the_nearer_descent() -> None:
    traj = _l_path()
    beside_the_column = np.array([0.08, 0.0, 0.04, 0.0])  # nearer the descent than the top
    assert traj.progress(0, beside_the_column, 0.0, 0.09) == pytest.approx(0.08, abs=0.01)
    assert traj.progress(0, beside_the_column, 0.0, 0.2) > 0.1
    assert traj.progress(0, np.array([0.0, 0.0, 0.1, 0.0]), 0.05, 0.1) == pytest.approx(0.05)


def test_an_arm_that_keeps_up_is_not_held_back() -> None:
    traj = _l_path()
    ts = 0.05 * np.arange(1, 11)
    for k, t in enumerate(ts[:-1]):
        at = traj.sample(0, np.array([t]))[0]
        np.testing.assert_allclose(
            traj.follow(0, at, ts[k + 1 :])[0], traj.sample(0, ts[k + 1 :])[0]
        )


# -- stage completion ------------------------------------------------------------------------
def _at_final_move(node: str, off: float, speed: float, **options):
    """A planner in ``node``'s stage whose path (8 cm along x) has been sent to its end.

    The acting agent is ``off`` [m] past the subgoal along x, moving at ``speed`` [m/s].
    Returns the planner and the observation 5 s after the path began.
    """
    task, obs = first_observation()
    planner = RekepPlanner(**options)
    planner.reset(task, obs)
    planner.idx = planner.rank[node]
    planner._enter_stage()
    (j,) = planner.stage.agents
    start = np.asarray(obs.q[j], float)
    goal = start + np.array([0.08, 0.0, 0.0, 0.0])
    planner.subgoal = goal[None].copy()
    planner.traj = paths.Trajectory(
        obs.t, (j,), [np.vstack([start, goal])], np.zeros(1), 0.5, 2.5, np.ones(4)
    )
    planner.need_plan = False
    q, qd = np.asarray(obs.q, float).copy(), np.zeros_like(obs.qd, dtype=float)
    q[j] = goal + np.array([off, 0.0, 0.0, 0.0])
    qd[j, 0] = speed
    late = dataclasses.replace(obs, t=obs.t + 5.0, q=q, qd=qd)
    planner._command(late)  # sends the path's last point: the final move begins
    return planner, late


def test_trajectory_is_sent_once_its_last_point_is_commanded() -> None:
    traj = _l_path()
    start, end = np.array([0.0, 0.0, 0.1, 0.0]), np.array([0.1, 0.0, 0.0, 0.0])
    traj.follow(0, start, 0.05 * np.arange(1, 11))
    assert not traj.sent
    traj.follow(0, end, 2.0 + 0.05 * np.arange(1, 11))  # too far along for one call
    assert not traj.sent
    for k in range(10):
        traj.follow(0, end, 2.0 + 0.05 * (k + np.arange(1, 11)))
    assert traj.sent


def test_a_release_ends_within_reach_tol_while_moving_as_in_rekep() -> None:
    """ReKep opens the gripper once its final move is within 3 cm: no rest, no constraint."""
    planner, late = _at_final_move("place_green", off=0.02, speed=0.3)
    assert not planner._node_holds(late)  # green is nowhere near blue
    out = planner.step(late)
    assert [e["node"] for e in out.record.events if e["type"] == "progress"] == ["place_green"]
    assert planner.stage.node != "place_green"
    planner, late = _at_final_move("place_green", off=0.02, speed=0.3, completion="observed")
    out = planner.step(late)
    assert not [e for e in out.record.events if e["type"] == "progress"]
    assert planner.stage.node == "place_green"


def test_a_final_move_that_does_not_arrive_ends_after_reach_timeout() -> None:
    planner, late = _at_final_move("place_green", off=0.05, speed=0.0)
    for k in range(20):  # 1 s of control steps: not reached, no re-plan either
        obs = dataclasses.replace(late, t=late.t + 0.05 * k)
        out = planner.step(obs)
        assert not out.record.events and "waypoint" not in out.record.times
    assert planner.final_t == pytest.approx(late.t)
    obs = dataclasses.replace(late, t=late.t + planner.options.reach_timeout)
    out = planner.step(obs)
    assert [e["node"] for e in out.record.events if e["type"] == "progress"] == ["place_green"]


def test_a_grasp_still_waits_for_rest_and_its_constraint() -> None:
    planner, late = _at_final_move("grasp_green", off=0.02, speed=0.3)
    assert not planner._reach_rule()
    out = planner.step(late)
    assert not [e for e in out.record.events if e["type"] == "progress"]
    assert planner.stage.node == "grasp_green"


def test_completion_must_be_a_known_rule() -> None:
    assert RekepPlanner.default_config()["completion"] == "reached"
    with pytest.raises(ConfigError, match=r"completion='.*'; valid: observed, reached"):
        RekepPlanner(completion="settled")
    with pytest.raises(ConfigError, match="reach_timeout"):
        RekepPlanner(reach_timeout=0.0)

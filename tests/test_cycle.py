"""Progression and backtracking of the cycle on hand-made graphs and observations."""

import numpy as np
import pytest
from goc_test_helpers import observe

from goc_framework import load_task
from goc_framework.mpc.cycle import GocMpc
from goc_framework.mpc.options import CycleOptions
from goc_framework.mpc.progression import node_holds
from goc_framework.planning.agent_rows import (
    HOME,
    PARK,
    WAIT,
    AgentRow,
    end_turns,
    plan_rows,
    spline_v0,
)

PICK_PLACE = {
    "name": "pick_place",
    "agents": [{"name": "a"}, {"name": "b"}],
    "keypoints": {"box": {"object": "box"}, "goal": {"position": [0.3, 0.0, 0.02]}},
    "nodes": [
        {"id": "grasp", "agent": "a", "constraints": [{"type": "grasp", "keypoint": "box"}]},
        {
            "id": "place",
            "agent": "a",
            "constraints": [
                {"type": "at", "keypoint": "box", "target": "goal", "tol": 0.01},
                {"type": "release", "keypoint": "box"},
            ],
        },
        {"id": "touch", "agent": "b", "constraints": [{"type": "grasp", "keypoint": "goal"}]},
    ],
    "edges": [
        {"from": "grasp", "to": "place", "constraints": [{"type": "hold", "keypoint": "box"}]},
        {"from": "place", "to": "touch"},
    ],
}
BOX = np.array([0.0, 0.0, 0.02])
GOAL = np.array([0.3, 0.0, 0.02])
FAR_B = [0.3, 0.4, 0.2, 0.0]


def controller(solvers, **opts) -> GocMpc:
    return GocMpc(load_task(PICK_PLACE), *solvers, options=CycleOptions(**opts))


def at(p) -> list[float]:
    return [*p, 0.0]


def reach_grasp(mpc: GocMpc) -> tuple:
    """Start next to the box, then observe agent a on its planned grasp waypoint."""
    obs = observe([at(BOX + np.array([0.0, -0.05, 0.0])), FAR_B], {"box": BOX})
    mpc.reset(obs)
    out = mpc.step(obs)
    assert "grasp" in mpc.remaining and not out.record.events
    w = mpc.cand.problem.waypoint(mpc.cand.solution.w, 0, "grasp")
    obs = observe([w, FAR_B], {"box": BOX}, t=0.05)
    return obs, mpc.step(obs)


def test_node_progresses_when_reached_and_gripper_closes(solvers) -> None:
    mpc = controller(solvers)
    _, out = reach_grasp(mpc)
    assert "grasp" not in mpc.remaining
    assert [e["node"] for e in out.record.events if e["type"] == "progress"] == ["grasp"]
    assert out.command.gripper_close.tolist() == [True, False]


def test_far_node_does_not_progress(solvers) -> None:
    mpc = controller(solvers)
    obs = observe([[0.0, -0.3, 0.2, 0.0], FAR_B], {"box": BOX})
    mpc.reset(obs)
    out = mpc.step(obs)
    assert mpc.remaining == {"grasp", "place", "touch"}
    assert not out.record.events
    # the command moves agent a toward the box
    step = out.command.positions[-1, 0, :3] - obs.q[0, :3]
    assert step @ (BOX - obs.q[0, :3]) > 0


def test_violated_hold_edge_backtracks_only_its_source(solvers) -> None:
    mpc = controller(solvers)
    reach_grasp(mpc)
    assert "grasp" not in mpc.remaining
    lifted = BOX + np.array([0.1, 0, 0.1])
    carried = observe([at(lifted), FAR_B], {"box": lifted}, t=0.1)
    out = mpc.step(carried)
    assert not [e for e in out.record.events if e["type"] == "backtrack"]
    away = BOX + np.array([0.2, 0.1, 0.0])
    knocked = observe([at(lifted), FAR_B], {"box": away}, t=0.15)
    out = mpc.step(knocked)
    backtracks = [e for e in out.record.events if e["type"] == "backtrack"]
    assert [(e["node"], e["agents"]) for e in backtracks] == [("grasp", [0])]
    assert mpc.remaining == {"grasp", "place", "touch"}
    assert out.command.gripper_close.tolist() == [False, False]


def test_node_waits_for_its_remaining_predecessor(solvers) -> None:
    # agent b sits exactly on its node `touch` and every other gate is open: the cutoff
    # is beyond the longest segment (tau_max), so any crossing is within it; b has no wait
    # point (it is on its node) and `touch` holds. Only `place`, still in R, keeps it back.
    opts = CycleOptions()
    mpc = controller(solvers, cutoff=2.0 * opts.tau_max)
    obs = observe([[0.0, -0.3, 0.2, 0.0], at(GOAL)], {"box": BOX})
    mpc.reset(obs)
    for i in range(3):
        seen = observe([[0.0, -0.3, 0.2, 0.0], at(GOAL)], {"box": BOX}, t=0.05 * i)
        out = mpc.step(seen)
        assert "touch" in mpc.remaining and "place" in mpc.remaining
        assert not out.record.events
        keys, _, _ = rows(mpc, seen)
        assert keys[1][0] == "touch"  # next on b's row: no wait point in front of it
        assert holds(mpc, "touch", mpc.memory.complete(seen))
    # the same scene with the predecessors done: nothing else kept `touch` back
    mpc.state.remaining -= {"grasp", "place"}
    out = mpc.step(observe([[0.0, -0.3, 0.2, 0.0], at(GOAL)], {"box": GOAL}, t=0.15))
    assert [e["node"] for e in out.record.events if e["type"] == "progress"] == ["touch"]
    assert mpc.remaining == set()


def test_all_nodes_done_finishes(solvers) -> None:
    mpc = controller(solvers)
    obs = observe([at(BOX), FAR_B], {"box": BOX})
    mpc.reset(obs)
    mpc.state.remaining = set()
    out = mpc.step(obs)
    assert mpc.done and mpc.status == "done"
    np.testing.assert_allclose(out.command.positions[0], obs.q)


def holds(mpc: GocMpc, node_id: str, obs) -> bool:
    """Whether ``node_id``'s constraints hold on ``obs`` (line 16 of Algorithm 1)."""
    opts = mpc.opts
    return node_holds(
        mpc.task, node_id, mpc.assign, obs, mpc.offsets, opts.epsilon, opts.max_keypoint_age
    )


def first_crossing(mpc: GocMpc, agent: int, t: float) -> tuple[str, float]:
    """The first point of ``agent``'s row in the last cycle and its crossing time from ``t``.

    Args:
        mpc: The controller after a cycle.
        agent: The agent.
        t: The time of the cycle's observation [s].

    Returns:
        The key of the agent's first spline point and ``Delta_j(0)``, the duration of the
        segment into it (the arrival recorded by the cycle's timing solve) [s].
    """
    mine = {k: a - t for (j, k), a in mpc.state.arrivals.items() if j == agent}
    key = min(mine, key=mine.__getitem__)
    return key, mine[key]


@pytest.mark.parametrize(("cutoff_over_tau_min", "progresses"), [(0.8, False), (1.5, True)])
def test_cutoff_gates_progression(solvers, cutoff_over_tau_min, progresses) -> None:
    # agent a is on its planned grasp waypoint and the grasp holds; its next crossing is a
    # segment of the timing problem, never shorter than tau_min. A cutoff below tau_min is
    # the only thing that keeps `grasp` from progressing; one above it lets it progress.
    tau_min = CycleOptions().tau_min
    cutoff = cutoff_over_tau_min * tau_min
    mpc = controller(solvers, cutoff=cutoff)
    obs, out = reach_grasp(mpc)
    key, crossing = first_crossing(mpc, 0, obs.t)
    assert key == "grasp"
    assert crossing >= tau_min - 1e-12
    assert holds(mpc, "grasp", mpc.memory.complete(obs))
    assert (crossing <= cutoff) is progresses
    progressed = [e["node"] for e in out.record.events if e["type"] == "progress"]
    assert progressed == (["grasp"] if progresses else [])
    assert ("grasp" in mpc.remaining) is not progresses
    if not progresses:  # and it never will, however long a sits on its waypoint
        for i in range(1, 4):
            out = mpc.step(observe([obs.q[0], FAR_B], {"box": BOX}, t=obs.t + 0.05 * i))
            assert "grasp" in mpc.remaining and not out.record.events


# -- wait points, park points, stops and turns ----------------------------------------------
def planned_rows(mpc: GocMpc, obs) -> list[AgentRow]:
    """The per-agent rows of the last cycle's plan, seen from ``obs``."""
    s = mpc.state
    return plan_rows(
        obs.q, obs.qd, mpc.cand, s.waiting, s.turning, s.last_gripper, mpc.row_settings
    ).rows


def rows(mpc: GocMpc, obs) -> tuple[list[list[str]], list[np.ndarray], list[np.ndarray]]:
    """The per-agent spline rows of the last cycle's plan, seen from ``obs``."""
    agent_rows = planned_rows(mpc, obs)
    return (
        [r.keys for r in agent_rows],
        [r.points for r in agent_rows],
        [r.stops for r in agent_rows],
    )


def distance_to_line(p, a, b) -> float:
    u = (b - a) / np.linalg.norm(b - a)
    r = p - a
    return float(np.linalg.norm(r - (r @ u) * u))


def test_wait_point_is_on_the_straight_approach_at_the_clearance(solvers) -> None:
    # b's `touch` waits for a's `place`: b waits on its straight line to the goal, just
    # outside min_distance of where a will place the box (not above the node)
    mpc = controller(solvers)
    obs = observe([[0.0, -0.3, 0.2, 0.0], FAR_B], {"box": BOX})
    mpc.reset(obs)
    mpc.step(obs)
    keys, points, stops = rows(mpc, obs)
    assert keys[1][0] == WAIT and stops[1][0]
    wait, node = points[1][1, :3], points[1][2, :3]
    assert distance_to_line(wait, obs.q[1, :3], node) < 1e-9
    blocker = mpc.cand.problem.waypoint(mpc.cand.solution.w, 0, "place")[:3]
    assert np.linalg.norm(wait - blocker) == pytest.approx(mpc.clearance_m)
    path = np.linalg.norm(wait - obs.q[1, :3]) + np.linalg.norm(node - wait)
    assert path == pytest.approx(np.linalg.norm(node - obs.q[1, :3]))  # no detour


def test_no_wait_point_when_the_blocking_waypoint_is_far(solvers) -> None:
    mpc = controller(solvers, min_distance=0.01, clearance=0.01)
    obs = observe([[0.0, -0.3, 0.2, 0.0], FAR_B], {"box": BOX})
    mpc.reset(obs)
    mpc.step(obs)
    keys, _, _ = rows(mpc, obs)
    assert WAIT not in keys[1]


def test_agent_without_nodes_parks_only_when_in_the_way(solvers) -> None:
    # b is done; sitting on a's place waypoint it backs off towards its start just far
    # enough, sitting far away it stays where it is; nobody returns home by default
    mpc = controller(solvers)
    start = observe([[0.0, -0.3, 0.2, 0.0], FAR_B], {"box": BOX})
    mpc.reset(start)
    mpc.remaining.discard("touch")
    mpc.step(start)
    keys, points, _ = rows(mpc, start)
    assert keys[1] == [] and len(points[1]) == 1
    place = mpc.cand.problem.waypoint(mpc.cand.solution.w, 0, "place")[:3]
    in_the_way = observe(
        [[0.0, -0.3, 0.2, 0.0], at(place + np.array([0.0, 0.0, 0.03]))], {"box": BOX}
    )
    mpc.step(in_the_way)
    keys, points, stops = rows(mpc, in_the_way)
    assert keys[1] == [PARK] and stops[1][-1]
    park = points[1][1, :3]
    others = np.array([w[:3] for w in mpc.cand.problem.waypoints(mpc.cand.solution.w)[0]])
    assert np.linalg.norm(others - park, axis=1).min() == pytest.approx(mpc.clearance_m)
    assert distance_to_line(park, in_the_way.q[1, :3], np.asarray(FAR_B[:3])) < 1e-9


def test_return_home_appends_the_start(solvers) -> None:
    mpc = controller(solvers, return_home=True)
    obs = observe([[0.0, -0.3, 0.2, 0.0], FAR_B], {"box": BOX})
    mpc.reset(obs)
    mpc.step(obs)
    keys, points, _ = rows(mpc, obs)
    assert [k[-1] for k in keys] == [HOME, HOME]
    np.testing.assert_allclose(points[1][-1], FAR_B)


def test_meeting_nodes_and_gripper_nodes_are_passed_at_rest(solvers) -> None:
    task = load_task("pick_and_pour")
    world_obs = observe(
        [[0.0, -0.3, 0.2, 0.0], [0.0, 0.3, 0.2, 0.0]],
        {"cup": [0.15, -0.3, 0.05], "container": [0.15, 0.3, 0.05], "handle": [0.15, 0.43, 0.075]},
    )
    mpc = GocMpc(task, *solvers)
    mpc.reset(world_obs)
    mpc.step(world_obs)
    keys, _, stops = rows(mpc, world_obs)
    at_rest = {
        k: bool(s)
        for key, stop in zip(keys, stops, strict=True)
        for k, s in zip(key, stop, strict=True)
    }
    assert at_rest["meet"] and at_rest["grasp_cup"] and at_rest["put_container"]
    assert at_rest["wait"]  # the container holder stays where it met: a zero-length segment
    assert not at_rest["pour"]  # the cup turns on through it (its tilt changes by ~2 rad)


def test_turning_agent_keeps_only_its_velocity_towards_its_next_point() -> None:
    points = [np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]]), np.zeros((1, 4))]
    turn_speed = CycleOptions().turn_speed
    moving = np.array([[0.1, 0.2, 0.0, 0.3], [0.0] * 4])
    turning = end_turns(moving, points, {0}, turn_speed)
    v0 = spline_v0(moving, points, turning)
    np.testing.assert_allclose(v0[0], [0.1, 0.0, 0.0, 0.3])  # across part left out
    assert turning == {0}
    slow = np.array([[0.1, 0.01, 0.0, 0.0], [0.0] * 4])
    turning = end_turns(slow, points, turning, turn_speed)
    np.testing.assert_allclose(spline_v0(slow, points, turning)[0], [0.1, 0.01, 0.0, 0.0])
    assert turning == set()


def test_approach_height_adds_vertical_approach_and_retreat(solvers) -> None:
    # with approach_height the grasp is approached from above and the sync rows still
    # name the same nodes (their knots move with the inserted points)
    h = 0.05
    mpc = controller(solvers, approach_height=h)
    obs = observe([[0.0, -0.3, 0.2, 0.0], FAR_B], {"box": BOX})
    mpc.reset(obs)
    mpc.step(obs)
    agent_rows = planned_rows(mpc, obs)
    keys, points = [r.keys for r in agent_rows], [r.points for r in agent_rows]
    knots = [r.knots for r in agent_rows]
    path = mpc.cand.paths.paths[0]
    for i, v in enumerate(path):
        assert keys[0][knots[0][i]] == v
        if mpc.task.nodes[v].gripper is not None:
            node = points[0][knots[0][i] + 1]
            above = points[0][knots[0][i]]
            assert np.allclose(above, node + np.array([0.0, 0.0, h, 0.0]))


def test_grasp_settle_follows_a_slip_but_not_a_knock_out(solvers) -> None:
    # the fingers centre the box by 8 mm right after the grasp: the offset follows it; a
    # knock-out (a jump far beyond the hold tolerance) is not followed and backtracks
    mpc = controller(solvers, grasp_settle=float("inf"))
    obs, _ = reach_grasp(mpc)
    grip = obs.q[0, :3]
    recorded = mpc.offsets["box"].copy()
    slipped = obs.keypoints["box"] + np.array([0.008, 0.0, 0.0])
    mpc.step(observe([obs.q[0], FAR_B], {"box": slipped}, t=0.1))
    np.testing.assert_allclose(mpc.offsets["box"], slipped - grip)
    assert not np.allclose(mpc.offsets["box"], recorded)
    away = BOX + np.array([0.2, 0.1, 0.0])
    out = mpc.step(observe([obs.q[0], FAR_B], {"box": away}, t=0.15))
    np.testing.assert_allclose(mpc.offsets["box"], slipped - grip)
    assert [e["node"] for e in out.record.events if e["type"] == "backtrack"] == ["grasp"]


def test_without_grasp_settle_the_recorded_offset_stays(solvers) -> None:
    mpc = controller(solvers)
    obs, _ = reach_grasp(mpc)
    recorded = mpc.offsets["box"].copy()
    slipped = obs.keypoints["box"] + np.array([0.008, 0.0, 0.0])
    mpc.step(observe([obs.q[0], FAR_B], {"box": slipped}, t=0.1))
    np.testing.assert_allclose(mpc.offsets["box"], recorded)


def meeting(shared: bool) -> dict:
    """Agent a reaches far to ``pa``, agent b a step to ``pb``: at one node of both (``E=``)
    or, ``shared=False``, at a node of each."""
    grasps = [
        {"type": "grasp", "keypoint": "pa", "actor": "a"},
        {"type": "grasp", "keypoint": "pb", "actor": "b"},
    ]
    nodes = (
        [{"id": "meet", "agents": ["a", "b"], "constraints": grasps}]
        if shared
        else [
            {"id": "meet_a", "agent": "a", "constraints": [{**grasps[0], "actor": "a"}]},
            {"id": "meet_b", "agent": "b", "constraints": [{**grasps[1], "actor": "b"}]},
        ]
    )
    return {
        "name": "meeting",
        "agents": [{"name": "a"}, {"name": "b"}],
        "keypoints": {"pa": {"position": [0.4, -0.3, 0.1]}, "pb": {"position": [0.0, 0.3, 0.1]}},
        "nodes": nodes,
        "edges": [],
    }


def test_agents_arrive_together_at_a_node_of_both(solvers) -> None:
    """docs/task-files.md: several agents at a node "meet there at the same instant".

    The planned arrival times t_j = sum of agent j's taus up to the node are equal; apart,
    the far reach of agent a takes far longer than agent b's step (so the rows matter).
    """
    start = [[0.0, -0.3, 0.1, 0.0], [0.0, 0.25, 0.1, 0.0]]
    obs = observe(start, {})
    apart = GocMpc(load_task(meeting(False)), *solvers)
    apart.reset(obs)
    apart.step(obs)
    alone_a, alone_b = apart.state.arrivals[(0, "meet_a")], apart.state.arrivals[(1, "meet_b")]
    assert alone_a - alone_b > 0.5, (alone_a, alone_b)  # measured 1.54 s and 0.52 s
    together = GocMpc(load_task(meeting(True)), *solvers)
    together.reset(obs)
    together.step(obs)
    t_a, t_b = together.state.arrivals[(0, "meet")], together.state.arrivals[(1, "meet")]
    assert t_a == pytest.approx(t_b, abs=1e-6)
    assert t_b - alone_b > 0.5  # b waits for a (measured 1.30 s, both)

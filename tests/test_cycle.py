"""Progression and backtracking of the cycle on hand-made graphs and observations."""

import numpy as np
import pytest
from conftest import observe

from goc_framework import load_task
from goc_framework.cycle import CycleOptions, GocMpc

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
    # agent b sits exactly on its node, but `place` (agent a) is not done yet
    mpc = controller(solvers)
    obs = observe([[0.0, -0.3, 0.2, 0.0], at(GOAL)], {"box": BOX})
    mpc.reset(obs)
    for _ in range(3):
        mpc.step(obs)
    assert "touch" in mpc.remaining


def test_all_nodes_done_finishes(solvers) -> None:
    mpc = controller(solvers)
    obs = observe([at(BOX), FAR_B], {"box": BOX})
    mpc.reset(obs)
    mpc.remaining = set()
    out = mpc.step(obs)
    assert mpc.done and mpc.status == "done"
    np.testing.assert_allclose(out.command.positions[0], obs.q)


@pytest.mark.parametrize("cutoff", [0.01])
def test_cutoff_gates_progression(solvers, cutoff) -> None:
    # far from the box the crossing is later than a tiny cutoff: nothing progresses even
    # though we fake the observation of the keypoint right at the gripper
    mpc = controller(solvers, cutoff=cutoff)
    obs = observe([[0.0, -0.3, 0.2, 0.0], FAR_B], {"box": BOX})
    mpc.reset(obs)
    mpc.step(obs)
    assert "grasp" in mpc.remaining

"""Reachable sets: the Workspace type, its rows in the waypoint problem, the cost model's test.

Every installed waypoint backend must keep each waypoint inside its agent's workspace where
the node's freedom (a ``distance`` ball) would otherwise pick a point outside it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from goc_framework import registry
from goc_framework.errors import GocError
from goc_framework.model.constraints import Reach, ReachHole
from goc_framework.model.graph import TaskGraph, with_workspaces
from goc_framework.model.task_file import load_task
from goc_framework.model.workspace import Workspace
from goc_framework.planning.assignment.candidates import WaypointContext, candidate
from goc_framework.planning.assignment.cost_model import AssignmentCostModel
from goc_framework.planning.problems.waypoint import WaypointOptions, WaypointProblem
from goc_framework.testing import installed

FEAS = 1e-4
"""Largest violation of a solved problem's constraints [m]."""
R_HELD = np.array([0.0, 0.0, -0.05])
"""Grasp offset of the held keypoint: ``p_k = W[:3] + R_HELD``."""
CENTRE = np.array([0.5, 0.0, 0.15])
"""Where the gripper puts the held keypoint on ``c`` (``c - R_HELD``)."""
Q0 = np.array([0.0, 0.0, 0.3, 0.0])


def fd_jacobian(c: Any, z: np.ndarray, h: float = 1e-6) -> np.ndarray:
    cols = []
    for i in range(z.size):
        e = np.zeros_like(z)
        e[i] = h
        cols.append((c.value(z + e) - c.value(z - e)) / (2 * h))
    return np.array(cols).T


# -- the value type ---------------------------------------------------------------------------


def test_workspace_excess_is_the_largest_violation() -> None:
    ws = Workspace(centre=np.zeros(3), r_min=0.2, r_max=0.8, upper=np.array([np.inf, 1.0, 0.5]))
    assert ws.contains(np.array([0.5, 0.0, 0.0]))
    assert ws.excess(np.array([0.1, 0.0, 0.0])) == pytest.approx(0.1)  # in the hole
    assert ws.excess(np.array([0.9, 0.0, 0.0])) == pytest.approx(0.1)  # beyond r_max
    assert ws.excess(np.array([0.0, 0.3, 0.6])) == pytest.approx(0.1)  # above the box
    assert ws.contains(np.array([0.9, 0.0, 0.0]), slack=0.1)
    np.testing.assert_allclose(ws.shell_value(np.array([0.0, 0.5, 0.0])), [-0.3, -0.3])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"r_min": 0.5, "r_max": 0.4},
        {"r_min": -0.1},
        {"centre": [0.0, 0.0]},
        {"lower": [0.0, 0.0, 1.0], "upper": [1.0, 1.0, 0.5]},
    ],
)
def test_workspace_refuses_bad_fields(kwargs: dict[str, Any]) -> None:
    with pytest.raises(GocError, match="workspace"):
        Workspace(**kwargs)


def test_reach_hole_jacobian_matches_finite_differences() -> None:
    c = ReachHole(centre=np.array([0.1, -0.2, 0.3]), r_min=0.4)
    rng = np.random.default_rng(0)
    for _ in range(20):
        z = rng.normal(size=c.size)
        np.testing.assert_allclose(c.jacobian(z), fd_jacobian(c, z), atol=1e-6)
    assert c.rows == 1


def test_with_workspaces_attaches_by_name_and_refuses_unknown_agents() -> None:
    task = load_task(_held_task())
    ws = Workspace(r_max=1.0)
    assert with_workspaces(task, {}) is task
    out = with_workspaces(task, {"a": ws})
    assert out.agents[0].workspace is ws and task.agents[0].workspace is None
    with pytest.raises(GocError, match="nobody"):
        with_workspaces(task, {"nobody": ws})


# -- the waypoint problem ----------------------------------------------------------------------


def _held_task(agents: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """Grasp ``k`` (done), then carry it to within 0.1 m of ``c``."""
    grasp = {"id": "g", "agent": "a", "constraints": [{"type": "grasp", "keypoint": "k"}]}
    carry = {
        "id": "carry",
        "agent": "a",
        "constraints": [{"type": "distance", "keypoint": "k", "other": "c", "max": 0.1}],
    }
    hold = {"from": "g", "to": "carry", "constraints": [{"type": "hold", "keypoint": "k"}]}
    return {
        "name": "workspace",
        "agents": agents or [{"name": "a"}],
        "keypoints": {"k": {"position": [0.0, 0.0, 0.0]}, "c": {"position": [0.5, 0.0, 0.1]}},
        "nodes": [grasp, carry],
        "edges": [hold],
    }


def _problem(task: TaskGraph) -> WaypointProblem:
    kps = {k: np.asarray(spec.position, float) for k, spec in task.keypoints.items()}
    ctx = WaypointContext(
        task, ("carry",), Q0[None], kps, {"k": R_HELD}, WaypointOptions(theta_scale=0.1)
    )
    cand = candidate(ctx, ())
    assert cand is not None
    return cand.problem


WORKSPACE = Workspace(
    centre=np.array([0.0, -0.2, 0.0]), r_min=0.55, r_max=2.0, upper=np.array([np.inf, 1.0, 0.16])
)
"""Keeps the gripper at least 0.55 m from ``(0, -0.2, 0)`` and at most 0.16 m high: the
ball's point nearest ``q0`` (0.49 m from there, 0.18 m high) is outside."""


def test_the_free_optimum_lies_outside_the_workspace() -> None:
    gap = CENTRE - Q0[:3]
    free = Q0[:3] + (np.linalg.norm(gap) - 0.1) * gap / np.linalg.norm(gap)
    assert WORKSPACE.excess(free) > 0.05


def test_workspace_rows_and_bounds_are_in_the_problem() -> None:
    prob = _problem(with_workspaces(load_task(_held_task()), {"a": WORKSPACE}))
    kinds = {type(t.constraint) for t in prob.terms}
    assert {Reach, ReachHole} <= kinds
    assert prob.upper[2] == pytest.approx(0.16)
    w = prob.w_guess.copy()
    jac = prob.jacobian(w + 0.01)
    cols = []
    for i in range(prob.n):
        e = np.zeros(prob.n)
        e[i] = 1e-6
        cols.append((prob.constraints(w + 0.01 + e) - prob.constraints(w + 0.01 - e)) / 2e-6)
    np.testing.assert_allclose(jac, np.array(cols).T, atol=1e-6)


@pytest.mark.parametrize("backend", installed("waypoint"))
def test_no_waypoint_is_planned_outside_the_workspace(backend: str) -> None:
    prob = _problem(with_workspaces(load_task(_held_task()), {"a": WORKSPACE}))
    solver = registry.create("waypoint", backend)
    sol = solver.solve(prob, prob.w_guess)
    assert sol.success, sol.info
    assert prob.violation(sol.w) <= FEAS
    wp = prob.waypoint(sol.w, 0, "carry")
    assert WORKSPACE.excess(wp[:3]) <= FEAS
    assert np.linalg.norm(wp[:3] - CENTRE) <= 0.1 + FEAS


# -- the cost model ----------------------------------------------------------------------------


def test_cost_model_counts_a_unit_outside_the_workspace_unreachable() -> None:
    agents = [{"name": "a"}, {"name": "b"}]
    task = load_task(
        {
            "name": "two",
            "agents": agents,
            "keypoints": {"k": {"position": [1.0, 0.0, 0.0]}},
            "subtasks": ["s"],
            "nodes": [
                {"id": "g", "subtask": "s", "constraints": [{"type": "grasp", "keypoint": "k"}]}
            ],
            "edges": [],
        }
    )
    near_b = Workspace(centre=np.array([1.0, 0.0, 0.0]), r_max=0.3)
    far = Workspace(centre=np.array([-1.0, 0.0, 0.0]), r_max=0.3)
    task = with_workspaces(task, {"a": far, "b": near_b})
    q0 = np.array([[-1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]])
    model = AssignmentCostModel(task, ("g",), q0, {"g": np.array([1.0, 0.0, 0.0])})
    assert not model.feasible([0]) and model.feasible([1])
    assert model.cost([0]) > model.cost([1]) + 100.0

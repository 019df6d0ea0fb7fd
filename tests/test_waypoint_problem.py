"""The waypoint problem builder: derivatives, the rigid-motion model, and its optimum."""

import importlib.metadata as md

import numpy as np
import pytest

from goc_framework.model.task_file import load_task
from goc_framework.planning.assignment.search import (
    SearchOptions,
    WaypointContext,
    candidate,
    search,
    solve_candidate,
)
from goc_framework.planning.problems.waypoint import WaypointOptions
from goc_framework.testing.waypoint_problems import KPS, Q0

SOLVERS = [
    pytest.param(ep, id=ep.name) for ep in md.entry_points(group="goc_framework.waypoint_solvers")
]


def context(remaining=None, offsets=None, keypoints=None):
    task = load_task("block_stacking")
    rem = tuple(v for v in task.order if remaining is None or v in remaining)
    return WaypointContext(task, rem, Q0, keypoints or KPS, offsets or {}, WaypointOptions())


@pytest.mark.parametrize("assign", [(0, 1, 0), (1, 1, 1), (0, 0, 1)])
def test_derivatives_match_finite_differences(assign) -> None:
    prob = candidate(context(), assign).problem
    rng = np.random.default_rng(1)
    w = prob.w_guess + 0.05 * rng.normal(size=prob.n)
    h = 1e-6
    eye = np.eye(prob.n)
    fd_grad = np.array(
        [(prob.objective(w + h * e) - prob.objective(w - h * e)) / (2 * h) for e in eye]
    )
    np.testing.assert_allclose(prob.gradient(w), fd_grad, atol=1e-6)
    fd_jac = np.array(
        [(prob.constraints(w + h * e) - prob.constraints(w - h * e)) / (2 * h) for e in eye]
    ).T
    np.testing.assert_allclose(prob.jacobian(w), fd_jac, atol=1e-6)


def test_rigid_model_carries_keypoints_with_the_holder() -> None:
    prob = candidate(context(), (0, 1, 0)).problem
    w = prob.w_guess
    # at place_red the red keypoint is wherever the left gripper is; green sits on red
    red_term = next(t for t in prob.terms if t.label == "place_red:at")
    np.testing.assert_allclose(red_term.z(w)[:3], prob.waypoint(w, 0, "place_red")[:3])
    green_term = next(t for t in prob.terms if t.label == "place_green:above")
    np.testing.assert_allclose(green_term.z(w)[3:], prob.waypoint(w, 0, "place_red")[:3])
    # the heuristic initial point already satisfies this problem
    assert prob.violation(w) < 1e-9


def test_held_keypoint_uses_recorded_offset() -> None:
    offsets = {"red": np.array([0.0, 0.0, -0.01])}
    remaining = {"place_red", "grasp_green", "place_green", "grasp_blue", "place_blue"}
    prob = candidate(context(remaining, offsets), (0, 1, 0)).problem
    term = next(t for t in prob.terms if t.label == "place_red:at")
    w = prob.w_guess
    np.testing.assert_allclose(term.z(w)[:3], prob.waypoint(w, 0, "place_red")[:3] + offsets["red"])
    np.testing.assert_allclose(prob.waypoint(w, 0, "place_red")[:3], KPS["goal"] - offsets["red"])


@pytest.mark.parametrize("ep", SOLVERS)
def test_solution_is_feasible_and_no_worse_than_the_guess(ep) -> None:
    solver = ep.load()()
    cand = solve_candidate(candidate(context(), (0, 1, 0)), solver, None)
    prob = cand.problem
    assert cand.solution.success
    assert prob.violation(cand.solution.w) <= 1e-4
    assert cand.solution.objective <= prob.objective(prob.w_guess) + 1e-9


@pytest.mark.parametrize("ep", SOLVERS)
def test_search_prefers_the_near_agent_for_each_block(ep) -> None:
    best, solves = search(context(), ep.load()(), (0, 0, 0), None, SearchOptions("exhaustive"))
    assert solves == 8
    assert best.assign[:2] == (0, 1)  # red is near the left agent, green near the right


@pytest.mark.parametrize("ep", SOLVERS)
def test_out_of_reach_object_has_no_feasible_assignment(ep) -> None:
    kps = dict(KPS, blue=np.array([3.0, 0.0, 0.02]))
    best, _ = search(context(keypoints=kps), ep.load()(), (0, 0, 0), None, SearchOptions())
    assert best is None


def test_refresh_in_place_equals_a_fresh_build() -> None:
    moved = {k: v + np.array([0.01, -0.02, 0.0]) for k, v in KPS.items()}
    q0 = Q0 + np.array([0.03, 0.01, -0.02, 0.1])
    old = candidate(context(), (0, 1, 0)).problem
    old.refresh(q0, moved)
    ctx = context(keypoints=moved)
    ctx.q0 = q0
    new = candidate(ctx, (0, 1, 0)).problem
    rng = np.random.default_rng(3)
    for _ in range(5):
        w = new.w_guess + 0.05 * rng.normal(size=new.n)
        assert old.objective(w) == pytest.approx(new.objective(w))
        np.testing.assert_allclose(old.constraints(w), new.constraints(w))
        np.testing.assert_allclose(old.jacobian(w), new.jacobian(w))


def test_constraints_no_waypoint_can_change_are_left_out() -> None:
    # with red already placed, an edge constraint "red stays at the goal" reads only
    # observed keypoints: it is a check for backtracking, not a term of the NLP (with the
    # planning tolerance it would make a red 8 mm off the goal infeasible)
    import dataclasses

    from goc_framework.model.constraints.primitives import At

    task = load_task("block_stacking")
    guard = At("red", "goal", tol=0.01)
    edges = tuple(
        dataclasses.replace(e, constraints=(guard,))
        if (e.source, e.target) == ("place_red", "place_green")
        else e
        for e in task.edges
    )
    task = dataclasses.replace(task, edges=edges)
    kps = {**KPS, "red": np.array([-0.004, -0.008, 0.02])}
    rem = tuple(v for v in task.order if v not in ("grasp_red", "place_red"))
    ctx = WaypointContext(task, rem, Q0, kps, {}, WaypointOptions())
    prob = candidate(ctx, (0, 1, 0)).problem
    assert not [t for t in prob.terms if t.label.startswith("place_red->place_green")]
    from goc_framework import registry

    cand = solve_candidate(candidate(ctx, (0, 1, 0)), registry.create("waypoint", "sqp"), None)
    assert cand.solution.success

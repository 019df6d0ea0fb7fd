"""The first plan with a budget: the cost model's best assignment, solved once, in ``reset``.

Oracles: a counting backend (how many NLPs ``reset`` solves), the NLP's own verdict (the
plan adopted is feasible), and the reach rows of a solved problem for :func:`out_of_reach`.
"""

from __future__ import annotations

import numpy as np
from test_anytime_search import start_context
from test_workspace_infeasible import _move_task

from goc_framework import registry
from goc_framework.model.task_file import load_task
from goc_framework.mpc.cycle import FIRST_SEARCH_MAX, GocMpc
from goc_framework.mpc.options import CycleOptions
from goc_framework.planning.assignment.candidates import (
    SearchOptions,
    WaypointContext,
    candidate,
    free_subtasks,
    reference_positions,
    solve_candidate,
)
from goc_framework.planning.assignment.cost_model import UNREACHABLE, AssignmentCostModel
from goc_framework.planning.assignment.search import FIRST_REPAIRS, model_first, out_of_reach
from goc_framework.planning.problems.waypoint import WaypointOptions, WaypointProblem
from goc_framework.planning.slots import WaypointSolution, WaypointSolver


class Counting(WaypointSolver):
    """The default backend, counting its solves."""

    name = "counting"

    def __init__(self) -> None:
        self.inner = registry.create("waypoint", "sqp")
        self.solves = 0

    def solve(self, problem: WaypointProblem, w0: np.ndarray) -> WaypointSolution:
        self.solves += 1
        return self.inner.solve(problem, w0)


def test_the_first_plan_is_one_feasible_solve_where_the_model_is_right() -> None:
    ctx = start_context("multi_stacking_8x3")
    solver = Counting()
    inc = (0,) * len(ctx.task.subtasks)
    first = model_first(ctx, solver, inc, None, SearchOptions())
    assert first is not None and np.isfinite(first.cost)
    assert 1 <= solver.solves <= SearchOptions().solve_top + 1


def test_reset_with_a_budget_adopts_the_first_plan_and_leaves_the_search_to_the_cycles() -> None:
    task = load_task("multi_stacking_20x6")  # 20 x 6 > FIRST_SEARCH_MAX: the greedy branch
    solver = Counting()
    mpc = GocMpc(
        task,
        solver,
        registry.create("timing", "varpro"),
        registry.create("horizon", "piqp"),
        CycleOptions(search_workers=0),
    )
    world = registry.create("env", "kinematic")
    obs = world.reset(task, 0)
    mpc.reset(obs)
    assert mpc.cand is not None and np.isfinite(mpc.cand.cost), "a feasible first plan"
    assert solver.solves <= FIRST_REPAIRS + 2, "greedy, its repairs, the incumbent"
    assert mpc.job is None and mpc.schedule.searched_epoch == -1, "the search is to come"
    mpc.step(obs)
    assert mpc.job is not None, "the first cycle starts the search"


def out_of_reach_context(box: list[float]) -> WaypointContext:
    task = load_task(_move_task(box, [0.0, 0.0, 0.02]))
    keypoints = {"box": np.array(box), "goal": np.array([0.0, 0.0, 0.02])}
    q0 = np.array([[0.0, -0.6, 0.3, 0.0], [0.0, 0.6, 0.3, 0.0]])
    return WaypointContext(task, task.order, q0, keypoints, {}, WaypointOptions())


def test_a_solve_outside_an_agents_reach_names_the_agent_and_the_subtask() -> None:
    # 'left' reaches 0.85 m around y = -0.6: a box at y = +0.45 is 1.05 m away, for 'right' 0.15
    ctx = out_of_reach_context([0.0, 0.45, 0.02])
    solver = registry.create("waypoint", "sqp")
    left = solve_candidate(candidate(ctx, (0,)), solver, None)  # type: ignore[arg-type]
    assert not np.isfinite(left.cost)
    assert out_of_reach(left, ctx.task) == {(0, 0)}
    right = solve_candidate(candidate(ctx, (1,)), solver, None)  # type: ignore[arg-type]
    assert np.isfinite(right.cost) and out_of_reach(right, ctx.task) == set()


def test_a_forbidden_pair_is_unreachable_in_the_model() -> None:
    ctx = out_of_reach_context([0.1, 0.1, 0.02])
    free, _ = free_subtasks(ctx.task, ctx.remaining)
    positions = reference_positions([candidate(ctx, (0,))])
    assert positions is not None
    model = AssignmentCostModel(ctx.task, ctx.remaining, ctx.q0, positions)
    assert model.feasible((0,)) and model.feasible((1,))
    before = model.cost((0,))
    model.forbid(0, 0)
    assert not model.feasible((0,)) and model.feasible((1,))
    assert model.cost((0,)) == before + UNREACHABLE * (1 + model.balance)
    assert model.greedy((0,), free) == [1]


def test_a_small_team_gets_the_whole_first_search_in_reset() -> None:
    task = load_task("multi_stacking_5x2")  # 5 free subtasks x 2 agents <= FIRST_SEARCH_MAX
    assert len(task.subtasks) * task.num_agents <= FIRST_SEARCH_MAX
    mpc = GocMpc(
        task,
        registry.create("waypoint", "sqp"),
        registry.create("timing", "varpro"),
        registry.create("horizon", "piqp"),
        CycleOptions(search_workers=0),
    )
    mpc.reset(registry.create("env", "kinematic").reset(task, 0))
    assert mpc.cand is not None and np.isfinite(mpc.cand.cost)
    assert mpc.schedule.searched_epoch == mpc.state.epoch, "no search left for the first cycle"

"""The cheap parts of an assignment search: memoised cost model, candidates built once, and
the SQP's early exit on an elastic slack that a larger penalty leaves unchanged."""

from __future__ import annotations

import numpy as np
import pytest
from goc_solvers.waypoint_sqp import SqpWaypointSolver

import goc_framework.planning.assignment.search as assignment
from goc_framework.model.task_file import load_task
from goc_framework.planning.assignment.cost_model import UNREACHABLE, AssignmentCostModel
from goc_framework.planning.assignment.search import SearchOptions, WaypointContext, search
from goc_framework.planning.problems.waypoint import WaypointOptions
from goc_framework.testing.waypoint_problems import KPS, Q0


def context(keypoints: dict[str, np.ndarray] | None = None) -> WaypointContext:
    graph = load_task("block_stacking")
    return WaypointContext(graph, graph.order, Q0, keypoints or KPS, {}, WaypointOptions())


def direct_length(model: AssignmentCostModel, j: int, ks: list[int]) -> float:
    """``L_j`` with every hop's norm evaluated in place (the oracle of the memo)."""
    pos, total = model.q0[j], 0.0
    for u in sorted((model.units[k] for k in ks), key=lambda u: u.key):
        if not u.reachable[j]:
            total += UNREACHABLE
        total += float(np.linalg.norm(u.first - pos)) + u.internal
        pos = u.last
    return total


def test_memoised_lengths_equal_the_norms_bit_for_bit() -> None:
    ctx = context()
    rng = np.random.default_rng(3)
    graph = ctx.task
    positions = {v: rng.normal(scale=0.3, size=4) for v in graph.nodes}
    model = AssignmentCostModel(graph, graph.order, Q0, positions)
    units = model.active
    for _ in range(50):
        ks = [k for k in units if rng.random() < 0.6]
        for j in range(graph.num_agents):
            assert model.agent_length(j, ks) == direct_length(model, j, ks)


def test_unreachable_units_are_penalised() -> None:
    ctx = context()
    graph = ctx.task
    far = {v: np.array([5.0, 5.0, 0.0, 0.0]) for v in graph.nodes}
    model = AssignmentCostModel(graph, graph.order, Q0, far)
    reachable = [u.reachable for u in model.units.values()]
    ks = model.active
    for j in range(graph.num_agents):
        n_out = sum(not r[j] for r in reachable)
        assert model.agent_length(j, ks) == direct_length(model, j, ks)
        assert model.agent_length(j, ks) >= n_out * UNREACHABLE


def test_model_search_builds_each_candidate_once(monkeypatch: pytest.MonkeyPatch) -> None:
    built: list[tuple[int, ...]] = []
    real = assignment.candidate

    def counting(ctx, assign):
        built.append(tuple(assign))
        return real(ctx, assign)

    monkeypatch.setattr(assignment, "candidate", counting)
    solver = SqpWaypointSolver()
    calls: list[int] = []
    real_solve = solver.solve

    def counted(*args: object, **kwargs: object) -> object:
        calls.append(1)
        return real_solve(*args, **kwargs)

    monkeypatch.setattr(solver, "solve", counted)
    best, solves = search(context(), solver, (0, 0, 0), None, SearchOptions())
    assert best is not None
    assert solves == len(calls) == 3  # the count is the NLP solves made (3 measured)
    assert len(built) == len(set(built))


@pytest.fixture
def infeasible_problem():
    """Block stacking with the blue block out of every arm's reach."""
    ctx = context(dict(KPS, blue=np.array([3.0, 0.0, 0.02])))
    cand = assignment.candidate(ctx, (0, 1, 0))
    assert cand is not None
    return cand.problem


def test_stalled_elastic_slack_ends_the_solve_early(infeasible_problem) -> None:
    prob = infeasible_problem
    early = SqpWaypointSolver().solve(prob, prob.w_guess)
    full = SqpWaypointSolver(stall_exit=False).solve(prob, prob.w_guess)
    for sol in (early, full):
        assert not sol.success
        assert sol.info["status"] == "infeasible"
        assert sol.violation > 1e-4
    assert early.info["qp_solves"] < full.info["qp_solves"]
    assert early.violation == pytest.approx(full.violation, rel=1e-3)


def test_stall_exit_keeps_feasible_solves_unchanged() -> None:
    cand = assignment.candidate(context(), (0, 1, 0))
    assert cand is not None
    prob = cand.problem
    a = SqpWaypointSolver().solve(prob, prob.w_guess)
    b = SqpWaypointSolver(stall_exit=False).solve(prob, prob.w_guess)
    assert a.success and b.success
    np.testing.assert_array_equal(a.w, b.w)


@pytest.mark.slow
def test_the_incumbent_is_solved_even_when_the_model_calls_it_unreachable(monkeypatch):
    """The model's reach test runs on heuristic points (a keypoint where it is, not where it
    will be put): a false "unreachable" must not drop the plan being carried out."""
    from goc_framework import load_task, registry
    from goc_framework.experiments.episode import run_episode
    from goc_framework.mpc.planner import GocMpcPlanner
    from goc_framework.perception.sources import GroundTruth
    from goc_framework.planning.assignment import cost_model

    monkeypatch.setattr(cost_model.AssignmentCostModel, "feasible", lambda self, a: False)
    planner = GocMpcPlanner(
        registry.create("waypoint", "slsqp"),
        registry.create("timing", "varpro"),
        registry.create("horizon", "piqp"),
    )
    world = registry.create("env", "kinematic")
    result = run_episode(world, GroundTruth(), planner, load_task("block_stacking"), 0, 40.0)
    assert result.metrics["success"], result.metrics["reason"]
    assert result.metrics["solver_failures"]["waypoint"] == 0

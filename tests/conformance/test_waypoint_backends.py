"""Conformance of every installed waypoint-slot backend on problems with known answers.

Every backend registered under ``goc_framework.waypoint_solvers`` is loaded with its default
settings and must, on each reference problem, return ``success=True`` at a point that is
feasible (``violation <= 1e-4``) and optimal (objective within ``1e-5`` of the closed-form
optimum, or within ``1e-4`` relative of a tight reference on the block-stacking problems).
A backend whose optional dependency is missing (``PluginError`` with an install hint) is
skipped; any other load error fails.

Notation: ``cbar(v) = sqrt(|S v|^2 + delta^2) - delta`` with ``S = diag(1, 1, 1, s_theta)``;
every small problem below is one agent ``a`` and a few nodes, built from a task dict.
"""

from __future__ import annotations

import functools
import importlib.metadata as md
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.optimize import minimize

from goc_framework.errors import PluginError
from goc_framework.model.task_file import load_task
from goc_framework.planning.assignment.search import WaypointContext, candidate
from goc_framework.planning.problems.waypoint import WaypointOptions, WaypointProblem
from goc_framework.planning.slots import WaypointSolver

GROUP = "goc_framework.waypoint_solvers"
BACKENDS = [pytest.param(ep, id=ep.name) for ep in md.entry_points(group=GROUP)]

FEAS = 1e-4
OPT_ABS = 1e-5
OPT_REL = 1e-4
OPTIONS = WaypointOptions()
S = np.array([1.0, 1.0, 1.0, OPTIONS.theta_scale])


@pytest.fixture(params=BACKENDS)
def solver(request: pytest.FixtureRequest) -> WaypointSolver:
    """A fresh instance of one backend with its default settings."""
    ep = request.param
    try:
        return ep.load()()
    except PluginError as exc:
        if "pip install" in str(exc):
            pytest.skip(str(exc))
        raise


def cbar(v) -> float:
    """The smoothed segment cost of a difference ``v`` (3 or 4 components)."""
    v = np.asarray(v, float)
    e = S * (v if len(v) == 4 else np.append(v, 0.0))
    return float(np.sqrt(e @ e + OPTIONS.delta**2) - OPTIONS.delta)


def build(task: dict, q0, remaining=None, offsets=None, assign=()) -> WaypointProblem:
    """The waypoint problem of a task dict with every keypoint at its fixed position."""
    graph = load_task(task)
    rem = tuple(v for v in graph.order if remaining is None or v in remaining)
    kps = {k: np.asarray(spec.position, float) for k, spec in graph.keypoints.items()}
    ctx = WaypointContext(
        graph, rem, np.atleast_2d(np.asarray(q0, float)), kps, offsets or {}, OPTIONS
    )
    cand = candidate(ctx, assign)
    assert cand is not None
    return cand.problem


def one_agent(nodes, edges=(), keypoints=None, agent=None) -> dict:
    """A task dict with the single agent ``a``."""
    return {
        "name": "conformance",
        "agents": [agent or {"name": "a"}],
        "keypoints": {k: {"position": list(p)} for k, p in (keypoints or {}).items()},
        "nodes": list(nodes),
        "edges": list(edges),
    }


@dataclass
class Known:
    """A problem, its optimum ``w_star`` (where unique) and optimal objective ``f_star``."""

    problem: WaypointProblem
    w_star: np.ndarray
    f_star: float
    check: np.ndarray | None = None
    """Mask of the components of ``w`` that the optimum pins down (default: all)."""


def grasp_box() -> Known:
    """Grasp box around a fixed keypoint: the optimum is the box point nearest to ``q0``."""
    task = one_agent(
        [
            {
                "id": "g",
                "agent": "a",
                "constraints": [{"type": "grasp", "keypoint": "k", "tol": 0.02}],
            }
        ],
        keypoints={"k": (0.3, 0.1, 0.05)},
    )
    q0 = np.array([0.0, 0.0, 0.2, 0.4])
    w = np.array([0.28, 0.08, 0.07, 0.4])  # clip(q0, k - tol, k + tol); the tilt is free
    return Known(build(task, q0), w, cbar(w - q0))


def grasp_box_and_tilt() -> Known:
    """The same box with a tilt limit: the tilt is clipped to its bound as well."""
    cons = [
        {"type": "grasp", "keypoint": "k", "tol": 0.02},
        {"type": "tilt", "keypoint": "k", "max": 0.1},
    ]
    task = one_agent(
        [{"id": "g", "agent": "a", "constraints": cons}], keypoints={"k": (0.3, 0.1, 0.05)}
    )
    q0 = np.array([0.0, 0.0, 0.2, 0.4])
    w = np.array([0.28, 0.08, 0.07, 0.1])
    return Known(build(task, q0), w, cbar(w - q0))


def _held(node: dict) -> dict:
    """Grasp node ``g`` (completed) -> ``node`` with ``k`` held along the edge."""
    return one_agent(
        [{"id": "g", "agent": "a", "constraints": [{"type": "grasp", "keypoint": "k"}]}, node],
        edges=[{"from": "g", "to": node["id"], "constraints": [{"type": "hold", "keypoint": "k"}]}],
        keypoints={"k": (0.0, 0.0, 0.0), "c": (0.5, 0.0, 0.1)},
    )


R_HELD = np.array([0.0, 0.0, -0.05])
"""Recorded grasp offset of the held keypoint: ``p_k = W[:3] + R_HELD``."""


def height_projection() -> Known:
    """A held keypoint lifted to ``z >= 0.3``: the optimum is the vertical projection."""
    task = _held(
        {
            "id": "lift",
            "agent": "a",
            "constraints": [{"type": "height", "keypoint": "k", "min": 0.3}],
        }
    )
    q0 = np.array([0.2, 0.1, 0.1, 0.0])
    prob = build(task, q0, remaining={"lift"}, offsets={"k": R_HELD})
    w = np.array([0.2, 0.1, 0.3 - R_HELD[2], 0.0])
    return Known(prob, w, cbar(w - q0))


def at_box() -> Known:
    """A held keypoint placed at a fixed one (``at``, tol 0.01): the nearest box point."""
    cons = [{"type": "at", "keypoint": "k", "target": "c", "tol": 0.01}]
    task = _held({"id": "place", "agent": "a", "constraints": cons})
    q0 = np.array([0.3, 0.1, 0.3, 0.0])
    prob = build(task, q0, remaining={"place"}, offsets={"k": R_HELD})
    centre = np.array([0.5, 0.0, 0.1]) - R_HELD
    w = np.append(np.clip(q0[:3], centre - 0.01, centre + 0.01), 0.0)
    return Known(prob, w, cbar(w - q0))


def distance_sphere() -> Known:
    """A held keypoint within 0.1 of a fixed one: the nearest point of a ball to ``q0``."""
    cons = [{"type": "distance", "keypoint": "k", "other": "c", "max": 0.1}]
    task = _held({"id": "carry", "agent": "a", "constraints": cons})
    q0 = np.array([0.0, 0.0, 0.3, 0.0])
    prob = build(task, q0, remaining={"carry"}, offsets={"k": R_HELD})
    centre = np.array([0.5, 0.0, 0.1]) - R_HELD  # where the gripper puts k on c
    gap = centre - q0[:3]
    dist = float(np.linalg.norm(gap))
    w = np.append(q0[:3] + (dist - 0.1) * gap / dist, 0.0)
    return Known(prob, w, cbar([dist - 0.1, 0.0, 0.0, 0.0]))


def distance_min_sphere() -> Known:
    """A held keypoint kept 0.2 away from a fixed one (non-convex): pushed out radially."""
    cons = [{"type": "distance", "keypoint": "k", "other": "c", "min": 0.2}]
    task = _held({"id": "carry", "agent": "a", "constraints": cons})
    q0 = np.array([0.45, 0.05, 0.2, 0.0])
    prob = build(task, q0, remaining={"carry"}, offsets={"k": R_HELD})
    centre = np.array([0.5, 0.0, 0.1]) - R_HELD
    gap = q0[:3] - centre
    dist = float(np.linalg.norm(gap))
    w = np.append(centre + 0.2 * gap / dist, 0.0)
    return Known(prob, w, cbar([0.2 - dist, 0.0, 0.0, 0.0]))


def reach_sphere() -> Known:
    """A wide grasp box cut by the reach sphere: the optimum is on the sphere."""
    task = one_agent(
        [
            {
                "id": "g",
                "agent": "a",
                "constraints": [{"type": "grasp", "keypoint": "k", "tol": 0.3}],
            }
        ],
        keypoints={"k": (0.4, 0.0, 0.3)},
        agent={"name": "a", "base": [0.0, 0.0, 0.0], "reach": 0.5},
    )
    q0 = np.array([0.8, 0.0, 0.3, 0.0])
    dist = float(np.linalg.norm(q0[:3]))
    w = np.append(0.5 * q0[:3] / dist, 0.0)
    return Known(build(task, q0), w, cbar([dist - 0.5, 0.0, 0.0, 0.0]))


def free_node_between() -> Known:
    """Box ``A``, free node ``M``, box ``B``: ``M`` is the midpoint of ``W(A) W(B)``."""
    nodes = [
        {"id": "A", "agent": "a", "constraints": [{"type": "grasp", "keypoint": "p1"}]},
        {"id": "M", "agent": "a"},
        {"id": "B", "agent": "a", "constraints": [{"type": "grasp", "keypoint": "p2"}]},
    ]
    edges = [{"from": "A", "to": "M"}, {"from": "M", "to": "B"}]
    task = one_agent(nodes, edges, keypoints={"p1": (0.3, 0.0, 0.05), "p2": (0.3, 0.3, 0.05)})
    q0 = np.array([0.0, 0.0, 0.3, 0.0])
    prob = build(task, q0)
    # A: the corner of its box nearest the path (x low, y high, z high); B: the face of its
    # box facing A; M: the midpoint (the smoothing makes the split exact)
    wa, wb = np.array([0.29, 0.01, 0.06, 0.0]), np.array([0.29, 0.29, 0.06, 0.0])
    wm = 0.5 * (wa + wb)
    w = np.zeros(prob.n)
    for v, wv in (("A", wa), ("M", wm), ("B", wb)):
        s = prob.index[(0, v)]
        w[s : s + 4] = wv
    check = np.ones(prob.n, bool)
    check[prob.index[(0, "M")] + 1] = False  # f is nearly flat along the line A-B
    return Known(prob, w, cbar(wa - q0) + 2 * cbar(wm - wa), check)


KNOWN: dict[str, Callable[[], Known]] = {
    f.__name__: f
    for f in (
        grasp_box,
        grasp_box_and_tilt,
        height_projection,
        at_box,
        distance_sphere,
        distance_min_sphere,
        reach_sphere,
        free_node_between,
    )
}


@pytest.mark.parametrize("case", list(KNOWN))
def test_known_optimum(solver: WaypointSolver, case: str) -> None:
    known = KNOWN[case]()
    prob = known.problem
    # the reference answer itself is feasible and has the stated objective
    assert prob.violation(known.w_star) <= 1e-9
    assert prob.objective(known.w_star) == pytest.approx(known.f_star, abs=1e-12)
    sol = solver.solve(prob, prob.w_guess)
    assert sol.success, sol.info
    assert prob.violation(sol.w) <= FEAS
    assert abs(prob.objective(sol.w) - known.f_star) <= OPT_ABS
    assert sol.objective == pytest.approx(prob.objective(sol.w), abs=1e-12)
    mask = known.check if known.check is not None else np.ones(prob.n, bool)
    np.testing.assert_allclose(sol.w[mask], known.w_star[mask], atol=1e-3)


# --- block stacking (tasks/block_stacking.yaml) --------------------------------------------

Q0 = np.array([[0.0, -0.3, 0.2, 0.0], [0.0, 0.3, 0.2, 0.0]])
KPS = {
    "red": np.array([0.1, -0.25, 0.02]),
    "green": np.array([0.1, 0.25, 0.02]),
    "blue": np.array([-0.15, 0.0, 0.02]),
    "goal": np.array([0.0, 0.0, 0.02]),
}
ASSIGNMENTS = [(0, 1, 0), (1, 0, 1), (0, 0, 0), (1, 1, 1), (0, 1, 1)]
SCENES = ["nominal", "jittered"]


def scene(name: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """``(q0, keypoints)`` of a named block-stacking scene."""
    if name == "nominal":
        return Q0, KPS
    rng = np.random.default_rng(7)
    kps = {k: v + np.append(rng.uniform(-0.03, 0.03, 2), 0.0) for k, v in KPS.items()}
    return Q0 + np.array([[0.05, 0.02, 0.05, 0.2], [-0.03, 0.04, -0.02, -0.1]]), kps


def stacking(name: str, assign: tuple[int, ...], **kps: np.ndarray) -> WaypointProblem:
    q0, base = scene(name)
    graph = load_task("block_stacking")
    ctx = WaypointContext(graph, graph.order, q0, {**base, **kps}, {}, OPTIONS)
    cand = candidate(ctx, assign)
    assert cand is not None
    return cand.problem


def _slsqp(prob: WaypointProblem, w0: np.ndarray) -> float | None:
    """Objective of a tight SLSQP run from ``w0``, or ``None`` when it ends infeasible."""
    cons = [
        {"type": "ineq", "fun": lambda w: -prob.constraints(w), "jac": lambda w: -prob.jacobian(w)}
    ]
    bounds = [
        (None if np.isinf(lo) else lo, None if np.isinf(hi) else hi)
        for lo, hi in zip(prob.lower, prob.upper, strict=True)
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = minimize(
            prob.objective,
            np.clip(w0, prob.lower, prob.upper),
            jac=prob.gradient,
            method="SLSQP",
            bounds=bounds,
            constraints=cons,
            options={"ftol": 1e-13, "maxiter": 1000},
        )
    return None if prob.violation(res.x) > 1e-7 else prob.objective(res.x)


@functools.cache
def reference(name: str, assign: tuple[int, ...]) -> float:
    """Best feasible objective of tight SLSQP runs from the guess and perturbed starts."""
    prob = stacking(name, assign)
    rng = np.random.default_rng(0)
    starts = [prob.w_guess] + [prob.w_guess + rng.normal(0, 0.05, prob.n) for _ in range(4)]
    found = [f for w0 in starts if (f := _slsqp(prob, w0)) is not None]
    assert found, "no feasible reference solution"
    return min(found)


@pytest.mark.parametrize("name", SCENES)
@pytest.mark.parametrize("assign", ASSIGNMENTS, ids=lambda a: "".join(map(str, a)))
def test_block_stacking_matches_reference(solver: WaypointSolver, name: str, assign) -> None:
    prob = stacking(name, assign)
    f_ref = reference(name, assign)
    sol = solver.solve(prob, prob.w_guess)
    assert sol.success, sol.info
    assert prob.violation(sol.w) <= FEAS
    assert abs(prob.objective(sol.w) - f_ref) <= OPT_REL * abs(f_ref)


def test_infeasible_problem_reports_failure(solver: WaypointSolver) -> None:
    prob = stacking("nominal", (0, 1, 0), blue=np.array([3.0, 0.0, 0.02]))  # out of reach
    sol = solver.solve(prob, prob.w_guess)
    assert not sol.success
    assert sol.w.shape == (prob.n,)
    assert sol.violation == pytest.approx(prob.violation(sol.w), abs=1e-12)
    assert sol.violation > FEAS


@pytest.mark.parametrize(
    "make",
    [
        lambda: stacking("nominal", (0, 1, 0)),
        lambda: stacking("jittered", (1, 0, 1)),
        lambda: distance_sphere().problem,
    ],
    ids=["stacking-nominal", "stacking-jittered", "distance-sphere"],
)
def test_warm_start_from_solution(solver: WaypointSolver, make) -> None:
    prob = make()
    cold = solver.solve(prob, prob.w_guess)
    assert cold.success
    warm = solver.solve(prob, cold.w.copy())
    assert warm.success
    assert warm.iterations <= cold.iterations
    assert abs(warm.objective - cold.objective) <= OPT_ABS
    np.testing.assert_allclose(warm.w, cold.w, atol=1e-4)


@pytest.mark.parametrize("name", SCENES)
def test_a_solve_stopped_at_deadlines_resumes_to_the_optimum(solver: WaypointSolver, name) -> None:
    # a deadline already past: a backend that can stop runs one iteration per call; resumed
    # from its last iterate call after call it must end where one whole solve ends
    prob = stacking(name, (0, 1, 0))
    f_ref = reference(name, (0, 1, 0))
    w, calls, sol = prob.w_guess.copy(), 0, None
    while calls < 500:
        calls += 1
        sol = solver.solve_until(prob, w, time.thread_time() - 1.0)
        assert sol.w.shape == (prob.n,)
        if sol.finished:
            break
        assert sol.iterations >= 1, "every call makes progress"
        w = sol.w
    assert sol is not None and sol.finished, f"still unfinished after {calls} calls"
    assert sol.success, sol.info
    assert prob.violation(sol.w) <= FEAS
    assert abs(prob.objective(sol.w) - f_ref) <= OPT_REL * abs(f_ref)


def test_a_deadline_far_ahead_changes_nothing(solver: WaypointSolver) -> None:
    prob = stacking("jittered", (1, 0, 1))
    whole = solver.solve(prob, prob.w_guess)
    until = solver.solve_until(prob, prob.w_guess, time.thread_time() + 3600.0)
    # (backends may warm-start their second call: the same point, not the same iterations)
    assert until.finished and whole.finished and until.success
    assert abs(until.objective - whole.objective) <= OPT_ABS
    np.testing.assert_allclose(until.w, whole.w, atol=1e-4)


def test_builtin_backends_are_registered() -> None:
    names = {ep.name for ep in md.entry_points(group=GROUP)}
    assert {"slsqp", "sqp", "ipopt"} <= names

"""Reference problems of the waypoint slot with known answers.

Notation: ``cbar(v) = sqrt(|S v|^2 + delta^2) - delta`` with ``S = diag(1, 1, 1, s_theta)``;
every small problem is one agent ``a`` and a few nodes, built from a task dict, whose
optimum follows from the geometry (a box, a ball, a sphere, a midpoint). The block-stacking
problems (``tasks/block_stacking.yaml``, shipped with the framework) are held to a tight
SLSQP reference from several starts.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import minimize

from goc_framework.model.task_file import load_task
from goc_framework.planning.assignment.search import WaypointContext, candidate
from goc_framework.planning.problems.waypoint import WaypointOptions, WaypointProblem

FEAS = 1e-4
"""Largest violation of a solution called feasible."""
OPT_ABS = 1e-5
"""Largest gap to a closed-form optimum."""
OPT_REL = 1e-4
"""Largest relative gap to the block-stacking reference."""
OPTIONS = WaypointOptions()
S = np.array([1.0, 1.0, 1.0, OPTIONS.theta_scale])


def cbar(v: ArrayLike) -> float:
    """The smoothed segment cost of a difference ``v`` (3 or 4 components)."""
    arr = np.asarray(v, float)
    e = S * (arr if len(arr) == 4 else np.append(arr, 0.0))
    return float(np.sqrt(e @ e + OPTIONS.delta**2) - OPTIONS.delta)


def build(
    task: Mapping[str, Any],
    q0: ArrayLike,
    remaining: set[str] | None = None,
    offsets: Mapping[str, np.ndarray] | None = None,
    assign: tuple[int, ...] = (),
) -> WaypointProblem:
    """The waypoint problem of a task dict with every keypoint at its fixed position."""
    graph = load_task(task)
    rem = tuple(v for v in graph.order if remaining is None or v in remaining)
    kps = {k: np.asarray(spec.position, float) for k, spec in graph.keypoints.items()}
    q = np.atleast_2d(np.asarray(q0, float))
    ctx = WaypointContext(graph, rem, q, kps, dict(offsets or {}), OPTIONS)
    cand = candidate(ctx, assign)
    assert cand is not None
    return cand.problem


def one_agent(
    nodes: Sequence[Mapping[str, Any]],
    edges: Sequence[Mapping[str, Any]] = (),
    keypoints: Mapping[str, Sequence[float]] | None = None,
    agent: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """A task dict with the single agent ``a``."""
    return {
        "name": "conformance",
        "agents": [dict(agent) if agent else {"name": "a"}],
        "keypoints": {k: {"position": list(p)} for k, p in (keypoints or {}).items()},
        "nodes": [dict(n) for n in nodes],
        "edges": [dict(e) for e in edges],
    }


@dataclass
class Known:
    """A problem, its optimum ``w_star`` (where unique) and optimal objective ``f_star``.

    Attributes:
        problem: The waypoint problem.
        w_star: The optimum.
        f_star: The optimal objective.
        check: Mask of the components of ``w`` that the optimum pins down (default: all).
    """

    problem: WaypointProblem
    w_star: np.ndarray
    f_star: float
    check: np.ndarray | None = None


def grasp_box() -> Known:
    """Grasp box around a fixed keypoint: the optimum is the box point nearest to ``q0``."""
    cons = [{"type": "grasp", "keypoint": "k", "tol": 0.02}]
    task = one_agent(
        [{"id": "g", "agent": "a", "constraints": cons}], keypoints={"k": (0.3, 0.1, 0.05)}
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


def _held(node: dict[str, Any]) -> dict[str, Any]:
    """Grasp node ``g`` (completed) -> ``node`` with ``k`` held along the edge."""
    grasp = {"id": "g", "agent": "a", "constraints": [{"type": "grasp", "keypoint": "k"}]}
    hold = {"from": "g", "to": node["id"], "constraints": [{"type": "hold", "keypoint": "k"}]}
    return one_agent(
        [grasp, node], edges=[hold], keypoints={"k": (0.0, 0.0, 0.0), "c": (0.5, 0.0, 0.1)}
    )


R_HELD = np.array([0.0, 0.0, -0.05])
"""Recorded grasp offset of the held keypoint: ``p_k = W[:3] + R_HELD``."""


def _held_problem(cons: list[dict[str, Any]], node: str, q0: np.ndarray) -> WaypointProblem:
    task = _held({"id": node, "agent": "a", "constraints": cons})
    return build(task, q0, remaining={node}, offsets={"k": R_HELD})


def height_projection() -> Known:
    """A held keypoint lifted to ``z >= 0.3``: the optimum is the vertical projection."""
    q0 = np.array([0.2, 0.1, 0.1, 0.0])
    prob = _held_problem([{"type": "height", "keypoint": "k", "min": 0.3}], "lift", q0)
    w = np.array([0.2, 0.1, 0.3 - R_HELD[2], 0.0])
    return Known(prob, w, cbar(w - q0))


def at_box() -> Known:
    """A held keypoint placed at a fixed one (``at``, tol 0.01): the nearest box point."""
    q0 = np.array([0.3, 0.1, 0.3, 0.0])
    cons = [{"type": "at", "keypoint": "k", "target": "c", "tol": 0.01}]
    prob = _held_problem(cons, "place", q0)
    centre = np.array([0.5, 0.0, 0.1]) - R_HELD
    w = np.append(np.clip(q0[:3], centre - 0.01, centre + 0.01), 0.0)
    return Known(prob, w, cbar(w - q0))


def distance_sphere() -> Known:
    """A held keypoint within 0.1 of a fixed one: the nearest point of a ball to ``q0``."""
    q0 = np.array([0.0, 0.0, 0.3, 0.0])
    cons = [{"type": "distance", "keypoint": "k", "other": "c", "max": 0.1}]
    prob = _held_problem(cons, "carry", q0)
    centre = np.array([0.5, 0.0, 0.1]) - R_HELD  # where the gripper puts k on c
    gap = centre - q0[:3]
    dist = float(np.linalg.norm(gap))
    w = np.append(q0[:3] + (dist - 0.1) * gap / dist, 0.0)
    return Known(prob, w, cbar([dist - 0.1, 0.0, 0.0, 0.0]))


def distance_min_sphere() -> Known:
    """A held keypoint kept 0.2 away from a fixed one (non-convex): pushed out radially."""
    q0 = np.array([0.45, 0.05, 0.2, 0.0])
    cons = [{"type": "distance", "keypoint": "k", "other": "c", "min": 0.2}]
    prob = _held_problem(cons, "carry", q0)
    centre = np.array([0.5, 0.0, 0.1]) - R_HELD
    gap = q0[:3] - centre
    dist = float(np.linalg.norm(gap))
    w = np.append(centre + 0.2 * gap / dist, 0.0)
    return Known(prob, w, cbar([0.2 - dist, 0.0, 0.0, 0.0]))


def reach_sphere() -> Known:
    """A wide grasp box cut by the reach sphere: the optimum is on the sphere."""
    cons = [{"type": "grasp", "keypoint": "k", "tol": 0.3}]
    task = one_agent(
        [{"id": "g", "agent": "a", "constraints": cons}],
        keypoints={"k": (0.4, 0.0, 0.3)},
        agent={"name": "a", "base": [0.0, 0.0, 0.0], "reach": 0.5},
    )
    q0 = np.array([0.8, 0.0, 0.3, 0.0])
    dist = float(np.linalg.norm(q0[:3]))
    w = np.append(0.5 * q0[:3] / dist, 0.0)
    return Known(build(task, q0), w, cbar([dist - 0.5, 0.0, 0.0, 0.0]))


def free_node_between() -> Known:
    """Box ``A``, free node ``M``, box ``B``: ``M`` is the midpoint of ``W(A) W(B)``."""
    nodes: list[dict[str, Any]] = [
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
"""The small problems with closed-form optima, by name."""

# --- block stacking (tasks/block_stacking.yaml) --------------------------------------------

Q0 = np.array([[0.0, -0.3, 0.2, 0.0], [0.0, 0.3, 0.2, 0.0]])
KPS = {
    "red": np.array([0.1, -0.25, 0.02]),
    "green": np.array([0.1, 0.25, 0.02]),
    "blue": np.array([-0.15, 0.0, 0.02]),
    "goal": np.array([0.0, 0.0, 0.02]),
}
ASSIGNMENTS = [(0, 1, 0), (1, 0, 1), (0, 0, 0), (1, 1, 1), (0, 1, 1)]
"""Agent assignments of the three stacking nodes that are checked."""
SCENES = ["nominal", "jittered"]


def scene(name: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """``(q0, keypoints)`` of a named block-stacking scene."""
    if name == "nominal":
        return Q0, KPS
    rng = np.random.default_rng(7)
    kps = {k: v + np.append(rng.uniform(-0.03, 0.03, 2), 0.0) for k, v in KPS.items()}
    return Q0 + np.array([[0.05, 0.02, 0.05, 0.2], [-0.03, 0.04, -0.02, -0.1]]), kps


def stacking(name: str, assign: tuple[int, ...], **kps: np.ndarray) -> WaypointProblem:
    """The block-stacking waypoint problem of scene ``name`` under ``assign``."""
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
    return None if prob.violation(res.x) > 1e-7 else float(prob.objective(res.x))


@functools.cache
def reference(name: str, assign: tuple[int, ...]) -> float:
    """Best feasible objective of tight SLSQP runs from the guess and perturbed starts."""
    prob = stacking(name, assign)
    rng = np.random.default_rng(0)
    starts = [prob.w_guess] + [prob.w_guess + rng.normal(0, 0.05, prob.n) for _ in range(4)]
    found = [f for w0 in starts if (f := _slsqp(prob, w0)) is not None]
    assert found, "no feasible reference solution"
    return min(found)


def out_of_reach() -> WaypointProblem:
    """Block stacking with the blue block 3 m away: no waypoint can grasp it."""
    return stacking("nominal", (0, 1, 0), blue=np.array([3.0, 0.0, 0.02]))


WARM: dict[str, Callable[[], WaypointProblem]] = {
    "stacking-nominal": lambda: stacking("nominal", (0, 1, 0)),
    "stacking-jittered": lambda: stacking("jittered", (1, 0, 1)),
    "distance-sphere": lambda: distance_sphere().problem,
}
"""The problems a warm start from a solution is checked on."""

"""ReKep's subgoal problem: where the acting agents must be when the stage completes.

The subgoal of a stage is the configuration ``W`` of its acting agents that satisfies the
stage's node constraints ``phi_v(W) <= 0`` closest to their current configurations. It is the
waypoint problem of goc-framework restricted to the one node ``v`` of the stage
(:func:`goc_framework.planning.problems.waypoint.build_waypoint_problem`): the same objective (the
smoothed distance from ``q0``), the same constraint rows and reach spheres, and the same
rigid-motion model (a keypoint carried into ``v`` is the holder's gripper plus its grasp
offset).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from goc_framework.model.graph import TaskGraph
from goc_framework.planning.problems.waypoint import (
    WaypointOptions,
    WaypointProblem,
    build_waypoint_problem,
)
from goc_framework.planning.traversal import agent_paths
from goc_rekep.stages import Stage

FREE_MARGIN = 0.3
"""Margin of the search box of agents without a reach sphere, around the scene [m]."""


def build_subgoal_problem(
    task: TaskGraph,
    stage: Stage,
    assign: tuple[int, ...],
    q0: np.ndarray,
    keypoints: Mapping[str, np.ndarray],
    offsets: Mapping[str, np.ndarray],
    options: WaypointOptions,
) -> WaypointProblem:
    """The one-node waypoint problem of ``stage`` (pure: no solver).

    Args:
        task: The task graph (with planning tolerances).
        stage: The current stage.
        assign: The static assignment.
        q0: ``(M, 4)`` current configurations.
        keypoints: Observed keypoint positions [m].
        offsets: Grasp offsets ``r_k`` of the keypoints held now [m].
        options: Waypoint problem settings.

    Returns:
        The problem; its decision vector stacks the acting agents' subgoal configurations.
    """
    actors = {stage.node: stage.agents}
    paths = agent_paths([stage.node], [], actors, task.num_agents)
    return build_waypoint_problem(
        task, [stage.node], assign, paths, actors, q0, keypoints, offsets, options
    )


def search_box(
    task: TaskGraph,
    problem: WaypointProblem,
    q0: np.ndarray,
    keypoints: Mapping[str, np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """The finite box of the global search over the subgoal.

    An agent with a reach sphere searches the sphere's bounding box; any other agent the
    bounding box of the scene (its start and every keypoint) grown by :data:`FREE_MARGIN`.
    Heights stay above the problem's ``z`` bound and tilts within ``[-pi, pi]``.
    """
    lo = np.array(problem.lower, float)
    hi = np.array(problem.upper, float)
    scene = np.vstack([q0[:, :3], *(np.asarray(p, float) for p in keypoints.values())])
    for (j, _v), s in problem.index.items():
        agent = task.agents[j]
        if agent.base is not None and agent.reach is not None:
            a_lo, a_hi = agent.base - agent.reach, agent.base + agent.reach
        else:
            a_lo, a_hi = scene.min(axis=0) - FREE_MARGIN, scene.max(axis=0) + FREE_MARGIN
        lo[s : s + 3] = np.maximum(lo[s : s + 3], a_lo)
        hi[s : s + 3] = np.minimum(hi[s : s + 3], np.maximum(a_hi, lo[s : s + 3] + 1e-3))
    return lo, hi

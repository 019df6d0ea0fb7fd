"""Task graph generators: plain dictionaries that ``parse_task`` loads.

See :func:`~goc_framework.model.task_file.parse_task`.

``multi_arm_stacking(n_objects, n_agents)``: the scalability study of the paper (Table IV):
``M`` agents evenly around a round table, facing its centre; ``N`` cubes on a ring between
them; towers of at most ``tower_height`` cubes on goals near the centre. Any agent may move
any cube (one subtask per cube); the cubes of a tower are placed bottom-up. The rings grow
with ``N`` (:func:`ring_radii`) so that cubes and towers keep their spacing at any size.
"""

from __future__ import annotations

import math
from typing import Any


def multi_arm_stacking(
    n_objects: int,
    n_agents: int,
    tower_height: int = 3,
    base_radius: float | None = None,
    reach: float = 0.9,
    object_radius: float | None = None,
    goal_radius: float | None = None,
    size: float = 0.04,
    jitter: float = 0.02,
) -> dict[str, Any]:
    """A multi-arm stacking task as a task-file mapping.

    Args:
        n_objects: ``N`` cubes.
        n_agents: ``M`` agents.
        tower_height: Cubes per tower (the last tower may be lower).
        base_radius: Distance of the agents' bases from the table centre [m]; ``None``:
            :func:`ring_radii`.
        reach: Each agent's reach [m].
        object_radius: Ring of the cubes' nominal positions [m]; ``None``: :func:`ring_radii`.
        goal_radius: Ring of the tower goals [m] (one goal at the centre for one tower);
            ``None``: :func:`ring_radii`.
        size: Cube edge [m].
        jitter: Uniform xy jitter of each cube [m].

    Returns:
        The task mapping (``name: multi_stacking_<N>x<M>``).
    """
    if n_objects < 1 or n_agents < 1 or tower_height < 1:
        raise ValueError("n_objects, n_agents and tower_height must be positive")
    half = size / 2
    n_towers = math.ceil(n_objects / tower_height)
    default = ring_radii(n_objects, n_towers, reach)
    base_radius = default[0] if base_radius is None else base_radius
    object_radius = default[1] if object_radius is None else object_radius
    goal_radius = default[2] if goal_radius is None else goal_radius
    agents = [
        {"name": f"arm{j}", "base": _ring(base_radius, j, n_agents, 0.0), "reach": reach}
        for j in range(n_agents)
    ]
    offset = math.pi / n_agents if n_agents > 1 else 0.0  # cubes between the arms
    objects = {
        f"c{i}": {
            "kind": "cube",
            "size": size,
            "position": _ring(object_radius, i, n_objects, offset, z=half),
            "jitter": jitter,
        }
        for i in range(n_objects)
    }
    goals = {
        f"goal{t}": {
            "position": [0.0, 0.0, half]
            if n_towers == 1
            else _ring(goal_radius, t, n_towers, offset, z=half)
        }
        for t in range(n_towers)
    }
    keypoints: dict[str, Any] = {name: {"object": name} for name in objects}
    keypoints.update(goals)
    nodes: list[dict[str, Any]] = []
    edges: list[dict[str, Any]] = []
    for i in range(n_objects):
        tower, level = divmod(i, tower_height)
        cube = f"c{i}"
        if level == 0:
            place = {"type": "at", "keypoint": cube, "target": f"goal{tower}", "tol": 0.01}
        else:
            below = f"c{i - 1}"
            place = {
                "type": "above",
                "keypoint": cube,
                "target": below,
                "height": size,
                "tol": 0.01,
            }
            edges.append({"from": f"place_{below}", "to": f"place_{cube}"})
        nodes.append(
            {
                "id": f"grasp_{cube}",
                "subtask": f"move_{cube}",
                "constraints": [{"type": "grasp", "keypoint": cube}],
            }
        )
        nodes.append(
            {
                "id": f"place_{cube}",
                "subtask": f"move_{cube}",
                "constraints": [place, {"type": "release", "keypoint": cube}],
            }
        )
        edges.append(
            {
                "from": f"grasp_{cube}",
                "to": f"place_{cube}",
                "constraints": [{"type": "hold", "keypoint": cube}],
            }
        )
    return {
        "name": f"multi_stacking_{n_objects}x{n_agents}",
        "agents": agents,
        "scene": {"objects": objects},
        "keypoints": keypoints,
        "subtasks": [f"move_c{i}" for i in range(n_objects)],
        "nodes": nodes,
        "edges": edges,
    }


CUBE_SPACING = 0.12
"""Least distance between neighbouring cubes' nominal positions on their ring [m]: with a
4 cm cube and 2 cm of jitter each, two can never overlap (``(0.04 + 2 * 0.02) * sqrt 2``)."""
TOWER_SPACING = 0.135
"""Least distance between neighbouring tower goals on their ring [m]."""
BASE_CLEARANCE = 0.25
"""How far the arms' bases stand outside the ring of cubes [m]."""
GOAL_MARGIN = 0.3
"""How far inside an arm's reach the goal ring lies, seen from its base [m]."""


def ring_radii(n_objects: int, n_towers: int, reach: float = 0.9) -> tuple[float, float, float]:
    """``(base, object, goal)`` ring radii [m] of a task with these many cubes and towers.

    ``r_o = max(0.4, s_c / (2 sin(pi / N)))`` keeps neighbouring cubes ``s_c``
    (:data:`CUBE_SPACING`) apart, ``r_b = max(0.65, r_o + BASE_CLEARANCE)`` puts the bases
    outside the cubes, and ``r_g = max(0.16, s_t / (2 sin(pi / T)), r_b - reach +
    GOAL_MARGIN)`` keeps the ``T`` goals :data:`TOWER_SPACING` apart and within the
    ``reach`` [m] of the arms. Up to (20, 6) these are the paper-sized table's 0.65, 0.4
    and 0.16 m.
    """
    obj = max(0.4, CUBE_SPACING / (2 * math.sin(math.pi / n_objects))) if n_objects > 1 else 0.4
    base = max(0.65, obj + BASE_CLEARANCE)
    spaced = TOWER_SPACING / (2 * math.sin(math.pi / n_towers)) if n_towers > 1 else 0.0
    goal = max(0.16, spaced, base - reach + GOAL_MARGIN)
    return round(base, 4), round(obj, 4), round(goal, 4)


def _ring(radius: float, i: int, n: int, phase: float, z: float = 0.0) -> list[float]:
    angle = phase + 2 * math.pi * i / n - math.pi / 2
    return [round(radius * math.cos(angle), 4), round(radius * math.sin(angle), 4), z]

"""Task graph generators: plain dictionaries that ``parse_task`` loads.

See :func:`~goc_framework.model.task_file.parse_task`.

``multi_arm_stacking(n_objects, n_agents)``: the scalability study of the paper (Table IV):
``M`` agents evenly around a round table, facing its centre; ``N`` cubes on a ring between
them; towers of at most ``tower_height`` cubes on goals near the centre. Any agent may move
any cube (one subtask per cube); the cubes of a tower are placed bottom-up.
"""

from __future__ import annotations

import math
from typing import Any


def multi_arm_stacking(
    n_objects: int,
    n_agents: int,
    tower_height: int = 3,
    base_radius: float = 0.65,
    reach: float = 0.9,
    object_radius: float = 0.4,
    goal_radius: float = 0.16,
    size: float = 0.04,
    jitter: float = 0.02,
) -> dict[str, Any]:
    """A multi-arm stacking task as a task-file mapping.

    Args:
        n_objects: ``N`` cubes.
        n_agents: ``M`` agents.
        tower_height: Cubes per tower (the last tower may be lower).
        base_radius: Distance of the agents' bases from the table centre [m].
        reach: Each agent's reach [m].
        object_radius: Ring of the cubes' nominal positions [m].
        goal_radius: Ring of the tower goals [m] (one goal at the centre for one tower).
        size: Cube edge [m].
        jitter: Uniform xy jitter of each cube [m].

    Returns:
        The task mapping (``name: multi_stacking_<N>x<M>``).
    """
    if n_objects < 1 or n_agents < 1 or tower_height < 1:
        raise ValueError("n_objects, n_agents and tower_height must be positive")
    half = size / 2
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
    n_towers = math.ceil(n_objects / tower_height)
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
    nodes, edges = [], []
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


def _ring(radius: float, i: int, n: int, phase: float, z: float = 0.0) -> list[float]:
    angle = phase + 2 * math.pi * i / n - math.pi / 2
    return [round(radius * math.cos(angle), 4), round(radius * math.sin(angle), 4), z]

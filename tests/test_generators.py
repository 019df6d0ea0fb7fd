"""The multi-arm stacking generator and the task files made from it."""

from __future__ import annotations

import copy
import itertools
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from goc_framework.model.generators import multi_arm_stacking
from goc_framework.model.task_file import builtin_task_dir, parse_task

CELLS = [(n, m) for m in (2, 3, 4) for n in (5, 8, 11)] + [(15, 4), (20, 6), (30, 8), (50, 10)]


@pytest.mark.parametrize(("n", "m"), CELLS)
def test_shipped_files_match_the_generator(n, m) -> None:
    shipped = yaml.safe_load((builtin_task_dir() / f"multi_stacking_{n}x{m}.yaml").read_text())
    assert shipped == multi_arm_stacking(n, m)


@pytest.mark.parametrize(("n", "m"), [(1, 1), (5, 2), (7, 3), (20, 6)])
def test_structure(n, m) -> None:
    task = parse_task(multi_arm_stacking(n, m))
    assert task.num_agents == m and len(task.subtasks) == n
    assert len(task.nodes) == 2 * n
    towers = -(-n // 3)
    goals = [k for k, spec in task.keypoints.items() if spec.position is not None]
    assert len(goals) == towers
    # every cube is reachable by at least one agent, and bases face the centre
    for i in range(n):
        pos = task.scene["objects"][f"c{i}"]["position"]
        assert any(
            ((a.base[0] - pos[0]) ** 2 + (a.base[1] - pos[1]) ** 2) ** 0.5 < a.reach
            for a in task.agents
        )
    # placements in a tower are ordered bottom-up
    for i in range(n):
        if i % 3:
            assert task.order.index(f"place_c{i - 1}") < task.order.index(f"place_c{i}")


def test_rejects_bad_sizes() -> None:
    with pytest.raises(ValueError):
        multi_arm_stacking(0, 2)


# --- an oracle written from the task's definition (docs/tasks.md), not from the generator ---
#
# ``multi_stacking_<N>x<M>``: N cubes, M arms around a round table, towers of three at goals
# near the centre; any agent may move any cube (one subtask per cube), and the cubes of a
# tower are placed bottom-up. The checks read the raw task-file mapping only.

TOWER = 3
"""Cubes per tower (docs/tasks.md: "towers of three"; the last may be lower)."""
SHIPPED = sorted(builtin_task_dir().glob("multi_stacking_*.yaml"))


def cell_of(path: Path) -> tuple[int, int]:
    """``(N, M)`` from a file name ``multi_stacking_<N>x<M>.yaml``."""
    n, m = path.stem.removeprefix("multi_stacking_").split("x")
    return int(n), int(m)


def only(items: list[Any], what: str) -> Any:
    """The single element of ``items``; fails naming ``what`` otherwise."""
    assert len(items) == 1, f"{what}: {len(items)} found, expected exactly one"
    return items[0]


def reachable(edges: list[tuple[str, str]], source: str) -> set[str]:
    """Every node with a path from ``source`` (breadth-first, ``source`` excluded)."""
    succ: dict[str, list[str]] = {}
    for a, b in edges:
        succ.setdefault(a, []).append(b)
    seen: set[str] = set()
    queue = deque(succ.get(source, []))
    while queue:
        v = queue.popleft()
        if v not in seen:
            seen.add(v)
            queue.extend(succ.get(v, []))
    return seen


def acyclic(nodes: list[str], edges: list[tuple[str, str]]) -> bool:
    """Whether the directed graph has no cycle (Kahn: every node can be removed)."""
    indegree = dict.fromkeys(nodes, 0)
    for _, b in edges:
        indegree[b] += 1
    ready = [v for v, d in indegree.items() if d == 0]
    removed = 0
    while ready:
        v = ready.pop()
        removed += 1
        for a, b in edges:
            if a == v:
                indegree[b] -= 1
                if indegree[b] == 0:
                    ready.append(b)
    return removed == len(nodes)


def check_multi_stacking(data: dict[str, Any], n: int, m: int) -> None:
    """Assert that a task mapping is the multi-stacking task ``(n, m)`` of docs/tasks.md.

    Args:
        data: The task file's mapping (as ``yaml.safe_load`` reads it).
        n: ``N`` cubes.
        m: ``M`` agents.
    """
    assert data["name"] == f"multi_stacking_{n}x{m}"
    # M > 1 arms around a round table: bases at one radius from its centre, evenly apart
    assert m > 1, "the table's centre is where the arms' bases are centred"
    agents = data["agents"]
    assert len(agents) == m and len({a["name"] for a in agents}) == m
    bases = np.array([a["base"] for a in agents], float)
    centre = np.append(bases[:, :2].mean(axis=0), 0.0)
    radii = np.linalg.norm(bases[:, :2] - centre[:2], axis=1)
    assert np.ptp(radii) < 1e-3 and np.all(bases[:, 2] == 0.0)
    angles = np.sort(np.arctan2(*(bases[:, :2] - centre[:2]).T[::-1]))
    gaps = np.diff(np.append(angles, angles[0] + 2 * np.pi))
    np.testing.assert_allclose(gaps, 2 * np.pi / m, atol=1e-3)
    # N cubes of one size, resting on the table, that cannot overlap whatever their jitter
    objects = data["scene"]["objects"]
    assert len(objects) == n and all(o["kind"] == "cube" for o in objects.values())
    size = only(sorted({float(o["size"]) for o in objects.values()}), "cube size")
    start = {c: np.array(o["position"], float) for c, o in objects.items()}
    jitter = {c: float(o.get("jitter", 0.0)) for c, o in objects.items()}
    assert all(p[2] == pytest.approx(size / 2) for p in start.values())
    for a, b in itertools.combinations(objects, 2):
        apart = np.abs(start[a][:2] - start[b][:2]).max()
        assert apart >= size + jitter[a] + jitter[b], f"{a} and {b} may overlap"
    # keypoints: one per cube, bound to it; the fixed ones are the tower goals
    kps = data["keypoints"]
    cube_kp = {k: spec["object"] for k, spec in kps.items() if "object" in spec}
    assert sorted(cube_kp.values()) == sorted(objects)
    goals = {k: np.array(spec["position"], float) for k, spec in kps.items() if "position" in spec}
    assert set(kps) == set(cube_kp) | set(goals)
    # one subtask per cube: grasp it, then place it (exactly once each in the whole graph)
    nodes = {v["id"]: v for v in data["nodes"]}
    assert len(nodes) == len(data["nodes"]) == 2 * n
    assert len(data["subtasks"]) == n and all("subtask" in v for v in nodes.values())

    def with_constraint(kind: str, kp: str) -> list[str]:
        return [
            v
            for v, node in nodes.items()
            for c in node["constraints"]
            if c["type"] == kind and c["keypoint"] == kp
        ]

    edges = [(e["from"], e["to"]) for e in data["edges"]]
    grasp, place, support, tol = {}, {}, {}, {}
    for kp in cube_kp:
        grasp[kp] = only(with_constraint("grasp", kp), f"grasp of {kp}")
        place[kp] = only(with_constraint("at", kp) + with_constraint("above", kp), f"place {kp}")
        assert with_constraint("release", kp) == [place[kp]], f"{kp} is let go where it is placed"
        sub = nodes[grasp[kp]]["subtask"]
        assert [v for v, node in nodes.items() if node["subtask"] == sub] == [grasp[kp], place[kp]]
        hold = only(
            [e for e in data["edges"] if (e["from"], e["to"]) == (grasp[kp], place[kp])], "hold"
        )
        assert [c["type"] for c in hold["constraints"]] == ["hold"]
        assert hold["constraints"][0]["keypoint"] == kp
        (target,) = [c for c in nodes[place[kp]]["constraints"] if c["type"] in ("at", "above")]
        if target["type"] == "at":  # on the table, at a goal
            assert target["target"] in goals and "offset" not in target
        else:  # on another cube, resting on it
            assert target["target"] in cube_kp and target["height"] == pytest.approx(size)
        tol[kp] = float(target["tol"])
        assert 0 < tol[kp] <= size / 2, "a cube lands at most half a cube off its support"
        support[kp] = target["target"]
    assert len(set(grasp.values()) | set(place.values())) == 2 * n
    # towers of three on the goals: chains goal <- base <- ... <- top, one per goal
    assert len(set(support.values())) == n, "no two cubes on the same support"
    assert sorted(goals) == sorted(s for s in support.values() if s in goals)
    level, tower = {}, {}
    for kp in cube_kp:
        chain = [kp]
        while chain[-1] not in goals:
            chain.append(support[chain[-1]])
            assert len(chain) <= n + 1, "a support cycle"
        level[kp], tower[kp] = len(chain) - 2, chain[-1]
    heights = sorted((sum(t == g for t in tower.values()) for g in goals), reverse=True)
    full, rest = divmod(n, TOWER)
    assert heights == [TOWER] * full + ([rest] if rest else []), f"tower heights {heights}"
    # goals on the table near the centre: nearer it than every cube's start and every base,
    # and far enough apart that towers (each within its placing tolerance) do not touch
    for g, p in goals.items():
        assert p[2] == pytest.approx(size / 2), g
        r = np.linalg.norm(p[:2] - centre[:2])
        nearest_cube = min(np.linalg.norm(s[:2] - centre[:2]) for s in start.values())
        assert r < min(nearest_cube, radii.min()), f"{g} is not near the centre"
    for a, b in itertools.combinations(goals, 2):
        assert np.abs(goals[a][:2] - goals[b][:2]).max() >= size + 2 * max(tol.values())
    # the graph: acyclic, and its edges are exactly the holds and the bottom-up placements
    assert acyclic(list(nodes), edges)
    bottom_up = {(place[support[kp]], place[kp]) for kp in cube_kp if support[kp] in cube_kp}
    holds = {(grasp[kp], place[kp]) for kp in cube_kp}
    assert set(edges) == holds | bottom_up, "edges: not exactly the holds and bottom-up orders"
    for kp in cube_kp:
        if support[kp] in cube_kp:  # placed on another only after that one is placed
            assert place[kp] in reachable(edges, place[support[kp]])
    # every cube can be done by one agent: one reaches both its start (any jitter) and its
    # place in its tower
    for kp, obj in cube_kp.items():
        slot = goals[tower[kp]] + np.array([0.0, 0.0, level[kp] * size])
        worst_start = np.linalg.norm(start[obj] - bases, axis=1) + jitter[obj] * np.sqrt(2)
        to_slot = np.linalg.norm(slot - bases, axis=1)
        reach = np.array([a["reach"] for a in agents], float)
        assert np.any((worst_start <= reach) & (to_slot <= reach)), f"no agent can move {kp}"


def test_every_multi_stacking_cell_of_the_docs_is_shipped() -> None:
    """docs/tasks.md: every cell of Table IV (N in 5, 8, 11; M in 2, 3, 4), 15x4 ... 100x20."""
    cells = {cell_of(p) for p in SHIPPED}
    beyond = {(15, 4), (20, 6), (30, 8), (50, 10), (100, 20)}
    assert cells == {(n, m) for n in (5, 8, 11) for m in (2, 3, 4)} | beyond


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_file_is_the_documented_task(path: Path) -> None:
    """The oracle on the file as shipped; the validated graph agrees on its size and order."""
    n, m = cell_of(path)
    data = yaml.safe_load(path.read_text())
    check_multi_stacking(data, n, m)
    task = parse_task(data)
    assert task.num_agents == m and len(task.subtasks) == n and len(task.nodes) == 2 * n


@pytest.mark.parametrize(("n", "m"), [(3, 2), (4, 2), (7, 3), (13, 5)])
def test_generated_cells_beyond_the_shipped_ones_are_the_documented_task(n: int, m: int) -> None:
    check_multi_stacking(multi_arm_stacking(n, m), n, m)


def _drop_edge(data: dict[str, Any]) -> None:
    data["edges"] = [e for e in data["edges"] if (e["from"], e["to"]) != ("place_c0", "place_c1")]


def _reverse_edge(data: dict[str, Any]) -> None:
    for e in data["edges"]:
        if (e["from"], e["to"]) == ("place_c0", "place_c1"):
            e["from"], e["to"] = "place_c1", "place_c0"


def _short_reach(data: dict[str, Any]) -> None:
    for agent in data["agents"]:
        agent["reach"] = 0.5


def _goal_off_centre(data: dict[str, Any]) -> None:
    data["keypoints"]["goal0"]["position"] = [0.6, 0.0, 0.02]


def _grasp_twice(data: dict[str, Any]) -> None:
    data["nodes"][2]["constraints"] = [{"type": "grasp", "keypoint": "c0"}]


def _one_tower_of_five(data: dict[str, Any]) -> None:
    for node in data["nodes"]:
        if node["id"] == "place_c3":
            node["constraints"][0] = {
                "type": "above",
                "keypoint": "c3",
                "target": "c2",
                "height": 0.04,
                "tol": 0.01,
            }
    data["edges"].append({"from": "place_c2", "to": "place_c3"})
    del data["keypoints"]["goal1"]


def _cycle(data: dict[str, Any]) -> None:
    data["edges"].append({"from": "place_c1", "to": "grasp_c0"})


@pytest.mark.parametrize(
    ("breakage", "message"),
    [
        (_drop_edge, "bottom-up"),
        (_reverse_edge, "bottom-up"),
        (_short_reach, "no agent can move"),
        (_goal_off_centre, "goal0 is not near the centre"),
        (_grasp_twice, "grasp of c0: 2 found"),
        (_one_tower_of_five, r"tower heights \[5\]"),
        (_cycle, "acyclic"),
    ],
    ids=lambda x: x.__name__.strip("_") if callable(x) else "",
)
def test_the_oracle_rejects_a_broken_task(breakage: Any, message: str) -> None:
    """The oracle is not vacuous: each way of breaking the 5x2 file fails the check it breaks."""
    data = yaml.safe_load((builtin_task_dir() / "multi_stacking_5x2.yaml").read_text())
    check_multi_stacking(copy.deepcopy(data), 5, 2)
    breakage(data)
    with pytest.raises(AssertionError, match=message):
        check_multi_stacking(data, 5, 2)

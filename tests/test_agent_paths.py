"""Agent paths and inter-agent tuples, on the paper's Fig. 2 and on hold sequencing."""

from goc_framework import agent_paths
from goc_framework.model.task_file import load_task
from goc_framework.planning.traversal import sequence_holds


def test_paper_figure_2() -> None:
    nodes = ["2", "3", "4", "5"]
    edges = [("2", "4"), ("3", "4"), ("3", "5"), ("4", "5")]
    actors = {"3": (0,), "2": (1,), "4": (1,), "5": (0, 1)}
    res = agent_paths(nodes, edges, actors, num_agents=2)
    assert res.paths == (("3", "5"), ("2", "4", "5"))
    assert (0, 0, 1, 1) in res.le
    assert (0, 1, 1, 2) in res.eq
    # rows implied by an agent's own order plus E= are not repeated
    assert len(res.le) == 1 and len(res.eq) == 1


def test_traversal_is_breadth_first() -> None:
    res = agent_paths(["a", "b", "c", "d"], [("a", "c"), ("b", "d")], {v: (0,) for v in "abcd"}, 1)
    assert res.order == ("a", "b", "c", "d")


def test_idle_agent_has_empty_path() -> None:
    res = agent_paths(["a"], [], {"a": (0,)}, 3)
    assert res.paths == (("a",), (), ())


def _bs_actors(task, assign):
    return {v: task.actors_of(task.nodes[v], assign) for v in task.order}


def test_one_agent_with_all_blocks_finishes_each_hold_before_next() -> None:
    task = load_task("block_stacking")
    rem = list(task.order)
    actors = _bs_actors(task, (0, 0, 0))
    edges = [(e.source, e.target) for e in task.edges_within(rem)]
    extra = sequence_holds(task, rem, edges, actors)
    assert extra is not None
    res = agent_paths(rem, edges + extra, actors, 2)
    path = res.paths[0]
    for colour in ("red", "green", "blue"):
        i = path.index(f"grasp_{colour}")
        assert path[i + 1] == f"place_{colour}"


def test_no_hold_order_means_infeasible() -> None:
    # one agent must carry a and b; b's place needs a's place first, and a's place needs
    # b's grasp first (a -> b ordering on both): no sequential order exists
    data = {
        "name": "t",
        "agents": [{"name": "x"}],
        "keypoints": {"a": {"object": "a"}, "b": {"object": "b"}, "g": {"position": [0, 0, 0]}},
        "nodes": [
            {"id": "ga", "agent": "x", "constraints": [{"type": "grasp", "keypoint": "a"}]},
            {"id": "pa", "agent": "x", "constraints": [{"type": "release", "keypoint": "a"}]},
            {"id": "gb", "agent": "x", "constraints": [{"type": "grasp", "keypoint": "b"}]},
            {"id": "pb", "agent": "x", "constraints": [{"type": "release", "keypoint": "b"}]},
        ],
        "edges": [
            {"from": "ga", "to": "pa", "constraints": [{"type": "hold", "keypoint": "a"}]},
            {"from": "gb", "to": "pb", "constraints": [{"type": "hold", "keypoint": "b"}]},
            {"from": "gb", "to": "pa"},
            {"from": "ga", "to": "pb"},
        ],
    }
    task = load_task(data)
    rem = list(task.order)
    actors = {v: (0,) for v in rem}
    edges = [(e.source, e.target) for e in task.edges_within(rem)]
    assert sequence_holds(task, rem, edges, actors) is None

"""The graph of constraints: order, ancestors, cut edges, actors, the assignment matrix."""

import numpy as np
import pytest

from goc_framework import load_task
from goc_framework.model.graph import GraphCycleError, assignment_matrix, topological_order


@pytest.fixture
def task():
    return load_task("block_stacking")


def test_ancestors_follow_edges(task) -> None:
    assert task.ancestors["grasp_red"] == frozenset()
    assert task.ancestors["place_green"] == {"grasp_red", "place_red", "grasp_green"}
    assert "grasp_blue" in task.ancestors["place_blue"]


def test_cut_edges_lead_from_done_into_remaining(task) -> None:
    remaining = {"place_red", "grasp_green", "place_green", "grasp_blue", "place_blue"}
    cut = task.cut_edges(remaining)
    assert [(e.source, e.target) for e in cut] == [("grasp_red", "place_red")]
    assert task.cut_edges(task.nodes) == []


def test_actors_follow_the_assignment(task) -> None:
    node = task.nodes["place_green"]
    assert task.actors_of(node, (0, 1, 0)) == (1,)
    assert task.actors_of(node, (0, 0, 0)) == (0,)
    assert task.subtasks_of(node) == (1,)


def test_assignment_matrix_is_row_stochastic() -> None:
    a = assignment_matrix((0, 1, 1), 2)
    np.testing.assert_array_equal(a, [[1, 0], [0, 1], [0, 1]])
    assert (a.sum(axis=1) == 1).all()


def test_topological_order_rejects_cycles() -> None:
    with pytest.raises(GraphCycleError) as err:
        topological_order(["a", "b", "c"], [("a", "b"), ("b", "c"), ("c", "b")])
    assert err.value.cycle == ["b", "c", "b"]

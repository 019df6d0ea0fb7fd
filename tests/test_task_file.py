"""Task files: the public schema loads; bad input gets a clear error naming the entry."""

import copy
from pathlib import Path

import pytest
import yaml

from goc_framework import TaskFileError, load_task
from goc_framework.model.task_file import builtin_task_dir

BASE = yaml.safe_load((builtin_task_dir() / "block_stacking.yaml").read_text())


def variant(**changes):
    data = copy.deepcopy(BASE)
    for path, value in changes.items():
        target = data
        keys = path.split("__")
        for k in keys[:-1]:
            target = target[int(k)] if k.isdigit() else target[k]
        last = keys[-1]
        if value is DELETE:
            del target[int(last) if last.isdigit() else last]
        else:
            target[int(last) if last.isdigit() else last] = value
    return data


DELETE = object()


@pytest.mark.parametrize("path", sorted(builtin_task_dir().glob("*.yaml")), ids=lambda p: p.stem)
def test_every_shipped_task_loads(path: Path) -> None:
    task = load_task(path)
    assert task.nodes and task.agents


def test_block_stacking_structure() -> None:
    task = load_task("block_stacking")
    assert [a.name for a in task.agents] == ["left", "right"]
    assert task.subtasks == ("move_red", "move_green", "move_blue")
    assert len(task.nodes) == 6 and len(task.edges) == 5
    assert task.nodes["grasp_red"].gripper == "close"
    assert task.nodes["place_red"].gripper == "open"
    assert {c.type_name for c in task.goal} == {"at", "above"}
    assert task.order.index("place_red") < task.order.index("place_green")


@pytest.mark.parametrize(
    ("data", "fragments"),
    [
        (
            variant(nodes__0__constraints__0__keypoint="purple"),
            ["nodes[0] (grasp_red)", "unknown keypoint 'purple'", "blue, goal, green, red"],
        ),
        (variant(nodes__0__subtask="move_black"), ["unknown subtask 'move_black'", "move_blue"]),
        (
            variant(nodes__0=dict(id="grasp_red", agent="middle", constraints=[])),
            ["unknown agent 'middle'", "left, right"],
        ),
        (variant(edges__3__to="nowhere"), ["edges[3].to", "unknown node 'nowhere'"]),
        (
            variant(nodes__1__constraints__0__type="near"),
            ["unknown constraint type 'near'", "above, apart, at"],
        ),
        (variant(nodes__1__constraints__0__target=DELETE), ["missing key(s): target"]),
        (variant(nodes__1__constraints__0__tol="tight"), ["tol", "must be a float"]),
        (variant(nodes__3__constraints__0__height=[1, 2]), ["height", "must be a float"]),
        (variant(nodes__1__constraints__0__colour="red"), ["unknown key(s) colour"]),
        (variant(agents__0__base=[0, 1]), ["agents[0].base", "3 numbers"]),
        (variant(nodes__1__id="grasp_red"), ["duplicate node id"]),
        (variant(keypoints__goal={"position": [5.0, 0.0, 0.02]}), ["out of every agent's reach"]),
        (variant(edges__0__constraints=[{"type": "hold"}]), ["missing key(s): keypoint"]),
        (
            variant(nodes__0__constraints=[{"type": "hold", "keypoint": "red"}]),
            ["`hold` is an edge constraint"],
        ),
        (variant(flavour="x"), ["unknown key(s) flavour"]),
    ],
)
def test_bad_input_names_the_entry(data, fragments) -> None:
    with pytest.raises(TaskFileError) as err:
        load_task(data)
    msg = str(err.value)
    for frag in fragments:
        assert frag in msg, msg


def test_cycle_is_named() -> None:
    data = variant()
    data["edges"].append({"from": "place_blue", "to": "grasp_red"})
    with pytest.raises(
        TaskFileError,
        match=r"cycle: .*grasp_red -> place_red -> place_green -> place_blue -> grasp_red",
    ):
        load_task(data)


def test_file_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(TaskFileError, match=r"bad\.yaml: not valid YAML"):
        load_task(bad)
    with pytest.raises(TaskFileError, match=r"unknown task; valid tasks: .*block_stacking"):
        load_task("no_such_task")


def test_sync_node_needs_explicit_actor() -> None:
    data = variant()
    data["nodes"].append(
        {
            "id": "both",
            "subtasks": ["move_red", "move_green"],
            "constraints": [{"type": "grasp", "keypoint": "red"}],
        }
    )
    with pytest.raises(TaskFileError, match="several actors"):
        load_task(data)
    data["nodes"][-1]["constraints"][0]["actor"] = "move_green"
    task = load_task(data)
    assert task.nodes["both"].constraints[0].actor_index == 1

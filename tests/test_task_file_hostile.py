"""Malformed and hostile task files: each is refused quickly with one clean TaskFileError
that names the file and the entry; valid tasks parse exactly as before the hardening."""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from goc_framework import TaskFileError, load_task
from goc_framework.model import yaml_safe
from goc_framework.model.generators import multi_arm_stacking
from goc_framework.model.graph import GraphCycleError, topological_order
from goc_framework.model.task_file import (
    MAX_TASK_AGENTS,
    MAX_TASK_NODES,
    builtin_task_dir,
    parse_task,
)
from goc_framework.model.yaml_safe import (
    LOADERS,
    MAX_ALIASES,
    MAX_DEPTH,
    MAX_FILE_BYTES,
    describe,
    parse_yaml,
)

BLOCKS = (builtin_task_dir() / "block_stacking.yaml").read_text()
EXAMPLE = (
    Path(__file__).resolve().parents[1]
    / "examples/third_party_plugin/src/goc_example_plugin/tasks/two_blocks.yaml"
)
"""Seconds a hostile file may take to be refused (each takes milliseconds)."""


def edited(old: str, new: str, text: str = BLOCKS) -> str:
    """``text`` (block_stacking) with one exact fragment replaced."""
    assert text.count(old) == 1, old
    return text.replace(old, new)


def refused(tmp_path: Path, text: str | bytes, *fragments: str) -> str:
    """Write ``text`` to a file, load it, and check the error names the file and ``fragments``."""
    path = tmp_path / "hostile.yaml"
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    with pytest.raises(TaskFileError) as err:
        load_task(path)
    msg = str(err.value)
    assert str(path) in msg, msg
    for frag in fragments:
        assert frag in msg, msg
    assert len(msg) < 2000, msg
    return msg


# --- reading the file -------------------------------------------------------------------


def test_a_file_that_is_not_utf8_is_refused(tmp_path: Path) -> None:
    data = edited("name: block_stacking", "name: caf\xe9").encode("latin-1")
    refused(tmp_path, data, "not UTF-8", "byte 0xe9", "line 5")


@pytest.mark.skipif(not Path("/proc/self/mem").exists(), reason="needs Linux /proc")
def test_an_unreadable_path_is_refused() -> None:
    with pytest.raises(TaskFileError, match=r"^/proc/self/mem: cannot be read"):
        load_task("/proc/self/mem")


def test_a_directory_and_a_too_long_name_are_refused(tmp_path: Path) -> None:
    folder = tmp_path / "dir.yaml"
    folder.mkdir()
    with pytest.raises(TaskFileError, match=r"dir\.yaml: a directory"):
        load_task(folder)
    with pytest.raises(TaskFileError, match="cannot be looked up"):
        load_task("x" * 5000)


@pytest.mark.parametrize("loader", LOADERS, ids=lambda c: c.__name__)
def test_a_duplicate_key_is_refused(
    tmp_path: Path, loader: type, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(yaml_safe, "TaskYamlLoader", loader)
    text = edited("    blue:  {kind: cube", "    red:   {kind: cube")
    refused(tmp_path, text, "scene.objects", "duplicate key 'red' at line 13 (first at line 11)")
    nested = edited("{type: grasp, keypoint: red}", "{type: grasp, keypoint: red, keypoint: blue}")
    refused(tmp_path, nested, "nodes[0].constraints[0]", "duplicate key 'keypoint' at line 21")


def test_merge_keys_may_still_override() -> None:
    data = parse_yaml("base: &b {tol: 0.01, type: at}\nc: {<<: *b, tol: 0.02}\n")
    assert data["c"] == {"tol": 0.02, "type": "at"}


def test_a_file_over_the_size_limit_is_refused(tmp_path: Path) -> None:
    refused(tmp_path, BLOCKS + "#" * MAX_FILE_BYTES, "larger than 256 KiB")


# --- names ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("old", "new", "fragments"),
    [
        (
            "{from: place_red,   to: place_green}",
            "{from: [place_red], to: place_green}",
            ["edges[3].from", "must be a node id (a string)", "['place_red']"],
        ),
        (
            "{type: grasp, keypoint: green}",
            "{type: [grasp], keypoint: green}",
            [
                "nodes[2] (grasp_green).constraints[0].type",
                "constraint type (a string)",
                "valid: above",
            ],
        ),
        (
            "{type: grasp, keypoint: red}",
            "{type: grasp, keypoint: {a: 1}}",
            ["nodes[0] (grasp_red).constraints[0] (grasp).keypoint", "keypoint name"],
        ),
        (
            "{type: at, keypoint: red, target: goal",
            "{type: at, keypoint: red, target: [goal]",
            ["(at).target", "must be a keypoint name (a string), got ['goal']"],
        ),
        (
            "subtask: move_red,   constraints: [{type: grasp",
            "subtask: [move_red], constraints: [{type: grasp",
            ["nodes[0] (grasp_red).subtask", "subtask name"],
        ),
        ("id: grasp_red,", "id: [grasp_red],", ["nodes[0].id", "node id (a string)"]),
        ("{name: left,", "{name: {l: 1},", ["agents[0].name", "agent name"]),
        ("  red:   {object: red}", "  1:   {object: red}", ["keypoints", "keypoint name", "got 1"]),
        ("  red:   {object: red}", "  [red]: {object: red}", ["keypoints", "key must be a name"]),
        ("{object: green}", "{object: [green]}", ["keypoints.green.object", "object name"]),
        ("    red:   {kind: cube", "    2.5: {kind: cube", ["scene.objects", "object name"]),
        ("    red:   {kind: cube", "    {a: 1}: {kind: cube", ["scene.objects", "not a mapping"]),
    ],
    ids=[
        "from",
        "type",
        "keypoint",
        "target",
        "subtask",
        "id",
        "agent",
        "kp-name",
        "kp-list",
        "kp-object",
        "scene-object",
        "scene-object-mapping",
    ],
)
def test_a_list_or_mapping_where_a_name_belongs_is_refused(
    tmp_path: Path, old: str, new: str, fragments: list[str]
) -> None:
    refused(tmp_path, edited(old, new), *fragments)


# --- numbers ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("old", "new", "fragments"),
    [
        ("base: [0.0, -0.6, 0.0]", "base: [.nan, -0.6, 0.0]", ["agents[0].base", "finite"]),
        ("base: [0.0,  0.6, 0.0]", "base: [0.0, .inf, 0.0]", ["agents[1].base", "finite"]),
        (
            "reach: 0.85}\n  - {name: right",
            "reach: .inf}\n  - {name: right",
            ["agents[0].reach", "finite"],
        ),
        (
            "{object: green}",
            "{object: green, offset: [0, -.inf, 0]}",
            ["keypoints.green.offset", "finite"],
        ),
        (
            "{type: grasp, keypoint: red}",
            "{type: grasp, keypoint: red, offset: [.nan, 0, 0]}",
            ["nodes[0] (grasp_red).constraints[0] (grasp).offset", "finite"],
        ),
        (
            "size: 0.04, position: [0.10, -0.25",
            "size: 1e308, position: [0.10, -0.25",
            ["scene.objects.red.size", "magnitude at most 100", "1e+308"],
        ),
        (
            "size: 0.04, position: [0.10,  0.25",
            "size: [0.04, .nan, 0.04], position: [0.10,  0.25",
            ["scene.objects.green.size[1]", "finite"],
        ),
        (
            "position: [-0.25, 0.00, 0.02]",
            "position: [-0.25, .inf, 0.02]",
            ["scene.objects.blue.position[1]", "finite"],
        ),
        (
            "goal:  {position: [0.0, 0.0, 0.02]}",
            "goal:  {position: [0.0, 0.0, .nan]}",
            ["keypoints.goal.position", "finite"],
        ),
        (
            "target: goal, tol: 0.01}",
            "target: goal, tol: .nan}",
            ["(at).tol", "positive finite number, got nan"],
        ),
        ("target: red, height: 0.04", "target: red, height: -.inf", ["(above).height", "finite"]),
        (
            "jitter: 0.03}\n    green",
            "jitter: .inf}\n    green",
            ["scene.objects.red.jitter", "finite"],
        ),
    ],
    ids=[
        "base-nan",
        "base-inf",
        "reach",
        "kp-offset",
        "grasp-offset",
        "size-1e308",
        "size-list",
        "position",
        "kp-position",
        "tol",
        "height",
        "jitter",
    ],
)
def test_a_non_finite_or_huge_number_is_refused(
    tmp_path: Path, old: str, new: str, fragments: list[str]
) -> None:
    refused(tmp_path, edited(old, new), *fragments)


def test_a_non_finite_number_anywhere_in_the_scene_is_refused(tmp_path: Path) -> None:
    text = edited("scene:\n  objects:\n", "scene:\n  liquid: {radius: .nan}\n  objects:\n")
    refused(tmp_path, text, "scene.liquid.radius", "must be a finite number, got nan")


def test_min_max_bounds_must_be_finite() -> None:
    data = multi_arm_stacking(2, 1)
    data["nodes"][0]["constraints"].append({"type": "height", "keypoint": "c0", "min": math.inf})
    with pytest.raises(TaskFileError, match=r"\(height\)\.min: must be a finite number, got inf"):
        parse_task(data)
    data["nodes"][0]["constraints"][-1] = {
        "type": "distance",
        "keypoint": "c0",
        "other": "c1",
        "max": -math.nan,
    }
    with pytest.raises(TaskFileError, match=r"\(distance\)\.max: must be a finite number"):
        parse_task(data)


# --- YAML 1.2 floats --------------------------------------------------------------------


def test_tol_written_1e_minus_3_is_the_float_0_001(tmp_path: Path) -> None:
    path = tmp_path / "tol.yaml"
    path.write_text(edited("target: goal, tol: 0.01}", "target: goal, tol: 1e-3}"))
    task = load_task(path)
    assert task.nodes["place_red"].constraints[0].tol == 0.001


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("1e-3", 0.001),
        ("1E5", 1e5),
        (".5", 0.5),
        ("-2.5e+3", -2500.0),
        ("2.", 2.0),
        ("1.5e3", 1500.0),
        ("+.inf", math.inf),
        ("-.Inf", -math.inf),
        ("12", 12),
        ("0x1f", 31),
        ("1e", "1e"),
        ("e3", "e3"),
        ("inf", "inf"),
        ("yes", True),
        ("~", None),
    ],
)
@pytest.mark.parametrize("loader", LOADERS, ids=lambda c: c.__name__)
def test_scalars_resolve_with_the_yaml_1_2_float_rule(text: str, value: Any, loader: type) -> None:
    got = parse_yaml(f"v: {text}\n", loader_class=loader)["v"]
    assert type(got) is type(value) and got == value


def test_nan_is_a_float_that_a_finite_entry_refuses() -> None:
    assert math.isnan(parse_yaml("v: .nan\n")["v"])


# --- nesting, cycles, aliases -----------------------------------------------------------


@pytest.mark.parametrize("loader", LOADERS, ids=lambda c: c.__name__)
@pytest.mark.parametrize("depth", [100, 1500, 5000])
@pytest.mark.parametrize("style", ["flow", "block"])
def test_deep_nesting_is_refused_quickly(
    tmp_path: Path, depth: int, style: str, loader: type, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(yaml_safe, "TaskYamlLoader", loader)
    if style == "flow":
        text = edited("name: block_stacking", "name: " + "[" * depth + "]" * depth)
    else:
        text = edited("name: block_stacking", "name:\n  " + "- " * depth + "x")
    refused(tmp_path, text, f"nested deeper than {MAX_DEPTH} levels", "(line ")


def _chain_task(n: int, cycle: bool) -> str:
    """``n`` one-agent nodes in a chain ``n0 -> n1 -> ...``, closed into a cycle or not."""
    nodes = "\n".join(f"  - {{id: n{i}, agent: a}}" for i in range(n))
    ends = range(n if cycle else n - 1)
    edges = "\n".join(f"  - {{from: n{i}, to: n{(i + 1) % n}}}" for i in ends)
    return (
        "name: ring\nagents: [{name: a}]\nkeypoints: {p: {position: [0, 0, 0]}}\n"
        f"nodes:\n{nodes}\nedges:\n{edges}\n"
    )


def test_a_2000_node_cycle_is_named_without_recursion(tmp_path: Path) -> None:
    msg = refused(tmp_path, _chain_task(2000, cycle=True), "edges: the graph has a cycle: n0 -> n1")
    assert "(2000 nodes in all)" in msg and msg.endswith("n1999 -> n0")
    ids = [f"n{i}" for i in range(5000)]
    with pytest.raises(GraphCycleError) as err:
        topological_order(ids, [*itertools.pairwise(ids), (ids[-1], ids[0])])
    assert err.value.cycle == [*ids, "n0"]


BOMB = "\n".join(
    ["lol0: &l0 [lol, lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    + [f"lol{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 10)}]" for i in range(1, 10)]
)
"""A "billion laughs": 10**9 strings once every alias is expanded."""


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ("goal:  {position: [0.0, 0.0, 0.02]}", "goal:  {position: *l9}"),
        ("name: block_stacking", "name: *l9"),
        (
            "    red:   {kind: cube, size: 0.04, position: [0.10, -0.25, 0.02], jitter: 0.03}",
            "    red:   *l9",
        ),
    ],
    ids=["position", "name", "scene-object"],
)
@pytest.mark.parametrize("loader", LOADERS, ids=lambda c: c.__name__)
def test_an_alias_bomb_is_refused_at_once(
    tmp_path: Path, old: str, new: str, loader: type, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(yaml_safe, "TaskYamlLoader", loader)
    msg = refused(tmp_path, BOMB + "\n" + edited(old, new), "YAML nodes with aliases expanded")
    assert "lol, lol" not in msg


@pytest.mark.parametrize(
    ("old", "new", "fragments"),
    [
        (
            "goal:  {position: [0.0, 0.0, 0.02]}",
            "goal:  {position: *l3}",
            ["keypoints.goal.position", "3 numbers [x, y, z], got a list of 10 items"],
        ),
        (
            "name: block_stacking",
            "name: *l3",
            ["name: must be a task name (a string), got a list of 10 items"],
        ),
        (
            "    red:   {kind: cube, size: 0.04, position: [0.10, -0.25, 0.02], jitter: 0.03}",
            "    red:   *l3",
            ["scene.objects.red: must be a mapping", "got a list of 10 items"],
        ),
    ],
    ids=["position", "name", "scene-object"],
)
def test_a_small_bomb_under_the_limit_is_described_not_expanded(
    tmp_path: Path, old: str, new: str, fragments: list[str]
) -> None:
    small = "".join(f"\n    {line}" for line in BOMB.splitlines()[:4])  # 10**4 strings
    text = edited("scene:\n", f"scene:\n  lols:{small}\n")  # anchors where any key goes
    text = (
        edited(old, new, text)
        if old != "name: block_stacking"
        else (edited(old + "\n", "", text) + "name: *l3\n")
    )
    refused(tmp_path, text, *fragments)


def test_too_many_aliases_and_a_recursive_alias_are_refused(tmp_path: Path) -> None:
    many = "a: &a 1\nb: [" + ", ".join(["*a"] * (MAX_ALIASES + 1)) + "]\n"
    refused(tmp_path, many, f"more than {MAX_ALIASES} aliases", "b[")
    refused(tmp_path, "a: &a [1, *a]\n", "alias *a inside its own anchor")


class Watched(list):
    """A list that counts how often its items are read (``describe`` must not read them)."""

    reads = 0

    def __iter__(self) -> Iterator[Any]:
        Watched.reads += 1
        return super().__iter__()

    def __getitem__(self, index: Any) -> Any:
        Watched.reads += 1
        return super().__getitem__(index)


def test_describe_never_expands_a_shared_value() -> None:
    shared: list[Any] = Watched(["lol"] * 10)
    for _ in range(9):
        shared = Watched([shared] * 10)  # 10**10 leaves if it were walked
    Watched.reads = 0
    assert describe(shared) == "a list of 10 items"
    assert describe({"a": shared, "b": 1}) == "a mapping with keys a, b"
    assert Watched.reads <= 1  # at most the top level's first items were looked at
    assert describe("x" * 10_000).endswith("...") and len(describe("x" * 10_000)) == 60
    assert describe([0, 1]) == "[0, 1]"


# --- graph rules ------------------------------------------------------------------------


def test_a_hold_of_a_keypoint_nobody_grasped_is_refused(tmp_path: Path) -> None:
    text = edited(
        "{from: grasp_blue,  to: place_blue,  constraints: [{type: hold, keypoint: blue}]}",
        "{from: grasp_blue,  to: place_blue,  constraints: [{type: hold, keypoint: red}]}",
    )
    refused(
        tmp_path,
        text,
        "edges[2] (grasp_blue -> place_blue).constraints[0] (hold).keypoint",
        "keypoint 'red' is not in the hand of subtask 'move_blue'",
        "that hand holds blue",
    )


def test_a_hold_chain_and_a_point_of_the_same_body_are_in_hand() -> None:
    data = multi_arm_stacking(1, 1)
    data["keypoints"]["c0_top"] = {"object": "c0", "offset": [0.0, 0.0, 0.02]}
    data["nodes"].insert(1, {"id": "lift", "subtask": "move_c0"})
    data["edges"] = [
        {"from": "grasp_c0", "to": "lift", "constraints": [{"type": "hold", "keypoint": "c0"}]},
        {"from": "lift", "to": "place_c0", "constraints": [{"type": "hold", "keypoint": "c0_top"}]},
    ]
    task = parse_task(data)
    assert [e.held_keypoints for e in task.edges] == [("c0",), ("c0_top",)]
    data["edges"][0]["constraints"] = []
    with pytest.raises(TaskFileError, match=r"edges\[1\] \(lift -> place_c0\).*holds nothing"):
        parse_task(data)


def test_a_task_larger_than_the_planner_handles_is_refused() -> None:
    assert parse_task(multi_arm_stacking(MAX_TASK_NODES // 2, MAX_TASK_AGENTS))
    # on the paper-sized table (the size guard, not the reach check, must refuse it)
    small_table = {"base_radius": 0.65, "object_radius": 0.4, "goal_radius": 0.16}
    big = multi_arm_stacking(MAX_TASK_NODES // 2 + 1, 6, **small_table)
    with pytest.raises(TaskFileError, match=rf"nodes: {MAX_TASK_NODES + 2} nodes: more than"):
        parse_task(big)
    crowd = multi_arm_stacking(4, MAX_TASK_AGENTS + 1)
    with pytest.raises(TaskFileError, match=rf"agents: {MAX_TASK_AGENTS + 1} agents.*at most"):
        parse_task(crowd)


def test_a_2000_node_task_file_is_refused_by_the_size_guard(tmp_path: Path) -> None:
    msg = "nodes: 2000 nodes: more than the planner handles"
    refused(tmp_path, _chain_task(2000, cycle=False), msg, f"at most {MAX_TASK_NODES}")


# --- valid tasks parse as before --------------------------------------------------------


LATER_FIELDS = {("Agent", "workspace")}
"""Fields added after the fingerprints were taken, which a task file cannot set: left out of
the picture while they hold ``None`` (what parsing gives them), so the old hashes hold."""


def _value(v: Any) -> Any:
    """A JSON-able, type-tagged picture of a parsed value (arrays and dataclasses included)."""
    if isinstance(v, np.ndarray):
        return ["nd", str(v.dtype), v.tolist()]
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        name = type(v).__name__
        return [
            name,
            {
                f.name: _value(getattr(v, f.name))
                for f in dataclasses.fields(v)
                if (name, f.name) not in LATER_FIELDS or getattr(v, f.name) is not None
            },
        ]
    if isinstance(v, dict):
        return {str(k): _value(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [type(v).__name__, [_value(x) for x in v]]
    if isinstance(v, float):
        return ["f", repr(v)]
    return [type(v).__name__, repr(v)]


def fingerprint(task: Any) -> str:
    """Hash of everything a parsed task holds: ids, actors, every constraint field, scene."""
    picture = {
        "name": task.name,
        "agents": _value(task.agents),
        "keypoints": _value(task.keypoints),
        "subtasks": _value(task.subtasks),
        "nodes": _value(task.nodes),
        "edges": _value(task.edges),
        "scene": _value(task.scene),
        "goal": _value(task.goal),
        "order": list(task.order),
        "reprs": [repr(c) for n in task.nodes.values() for c in n.constraints]
        + [repr(c) for e in task.edges for c in e.constraints],
    }
    return hashlib.sha256(json.dumps(picture, sort_keys=True).encode()).hexdigest()[:20]


BEFORE = {
    "block_stacking": "5018f87b40c26f483d78",
    "cloth_folding": "af3f2518c634ae9f9671",
    "multi_stacking_11x2": "2e8f839bae4d84fbeaeb",
    "multi_stacking_11x3": "00d3a8900a57fe5e2788",
    "multi_stacking_11x4": "247eddf36890b997f375",
    "multi_stacking_15x4": "5dc0a0b24a33a92d406f",
    "multi_stacking_20x6": "d8f0a7de09378cc66009",
    "multi_stacking_5x2": "a882ea3a4f4a1710b3db",
    "multi_stacking_5x3": "368e507f4860d8c5ec7c",
    "multi_stacking_5x4": "357876a414638920f255",
    "multi_stacking_8x2": "c22d3c9bc7adb62bca5e",
    "multi_stacking_8x3": "74f26b7f7ad7334327af",
    "multi_stacking_8x4": "9ea87a84964be7c3db54",
    "pick_and_pour": "017a42c2dd9917435066",
    "two_robot_stack_cube": "33372aaafc2028376668",
    "two_blocks": "839c89aa7ee2f38f6017",
}
""":func:`fingerprint` of every shipped task, taken with the loader before this hardening."""
ADDED = {
    "multi_stacking_30x8": "1701ff23dd8d823cc822",
    "multi_stacking_50x10": "05fefe67f7ba7844a6da",
    "multi_stacking_100x20": "da28c1c3ad8f1316d879",
    "stack_pyramid": "6d7f334ba921cca1284b",
    "two_robot_stack_cube_lift_first": "d51cbc2252b5418eb66f",
    "pick_cube": "9793495058944e5f5197",
    "place_sphere": "bf91c00eb0f60149c1c3",
    "pull_cube": "ae32a5f93d07788975ab",
    "push_cube": "75b3cd32db12ee7dbdae",
    "stack_cube": "00c1e5b19a5140c91fb9",
    "two_robot_pick_cube": "1936595ce3b65c177965",
    "two_robot_stack_cube_distance": "bdc9285549681bf5f527",
}
"""Tasks shipped after it, fingerprinted when they were added (a later change of how they
parse shows here)."""


@pytest.mark.parametrize(
    "path",
    [*sorted(builtin_task_dir().glob("*.yaml")), EXAMPLE],
    ids=lambda p: p.stem,
)
def test_every_shipped_task_parses_to_the_same_graph(path: Path) -> None:
    assert fingerprint(load_task(path)) == {**BEFORE, **ADDED}[path.stem]


def test_every_shipped_task_is_fingerprinted() -> None:
    shipped = {p.stem for p in builtin_task_dir().glob("*.yaml")} | {EXAMPLE.stem}
    assert shipped == set(BEFORE) | set(ADDED)


# --- the command line -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("old", "new", "fragment"),
    [
        (
            "{from: place_red,   to: place_green}",
            "{from: [place_red], to: place_green}",
            "edges[3].from",
        ),
        ("goal:  {position: [0.0, 0.0, 0.02]}", "goal:  {position: *l9}", "aliases expanded"),
    ],
    ids=["name-list", "alias-bomb"],
)
def test_goc_run_exits_2_with_one_message(
    tmp_path: Path, old: str, new: str, fragment: str
) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text((BOMB + "\n" if "*l9" in new else "") + edited(old, new))
    goc = Path(sys.executable).with_name("goc")
    res = subprocess.run(
        [str(goc), "run", f"task={path}", "env=kinematic"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("error:") == 1 and str(path) in res.stderr and fragment in res.stderr
    assert "Traceback" not in res.stderr

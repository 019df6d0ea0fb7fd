"""The constraint registry: every registered type parses, declares its affinity truthfully,
drives the task-file error messages, and renders the docs' constraint table."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

from goc_framework import TaskFileError, load_task
from goc_framework.errors import choices
from goc_framework.model.constraints import (
    CONSTRAINT_TYPES,
    Above,
    At,
    Constraint,
    Grasp,
    Height,
    Reach,
    Tilt,
    constraint_table,
    is_affine,
    register,
)
from goc_framework.model.constraints.base import Arg, keypoint

DOCS = Path(__file__).resolve().parents[1] / "docs" / "task-files.md"
START, END = "<!-- constraint-table:start -->", "<!-- constraint-table:end -->"
TYPES = [pytest.param(name, id=name) for name in CONSTRAINT_TYPES]
KEYPOINTS = {"p": [0.1, 0.2, 0.3], "q": [0.4, -0.1, 0.2]}
SAMPLE = {"number": 0.5, "positive": 0.5, "vec3": [0.0, 0.0, 0.1]}


def _values(args: list[Arg]) -> dict[str, Any]:
    """Sample values for ``args``: keypoints ``p`` then ``q``, numbers 0.5, ``[0, 0, 0.1]``."""
    names = iter(KEYPOINTS)
    return {a.name: next(names) if a.kind == "keypoint" else SAMPLE[a.kind] for a in args}


def minimal_entry(cls: type[Constraint]) -> tuple[dict[str, Any], int]:
    """The smallest entry of a type and the number of actors its node needs.

    The required arguments, plus optional numbers in order while the type's own rule
    (``check_entry``) rejects the entry (``distance`` / ``tilt`` need ``min`` or ``max``).
    """
    args = [a for a in cls.args if a.required]
    for extra in [a for a in cls.args if not a.required and a.kind in SAMPLE]:
        if cls.check_entry(_values(args), 2) is None:
            break
        args.append(extra)
    values = _values(args)
    n_actors = 1 if cls.check_entry(values, 1) is None else 2
    assert cls.check_entry(values, n_actors) is None, f"no minimal entry for {cls.type_name}"
    return {"type": cls.type_name, **values}, n_actors


def task_with(entry: dict[str, Any], where: str, n_actors: int = 1) -> dict[str, Any]:
    """A two-agent task holding ``entry`` at node ``n0``, on edge ``n0 -> n1`` or as goal."""
    n0: dict[str, Any] = (
        {"id": "n0", "agents": ["a", "b"]} if n_actors == 2 else {"id": "n0", "agent": "a"}
    )
    edge: dict[str, Any] = {"from": "n0", "to": "n1"}
    task: dict[str, Any] = {
        "name": "registry",
        "agents": [{"name": "a"}, {"name": "b"}],
        "keypoints": {k: {"position": p} for k, p in KEYPOINTS.items()},
        "nodes": [n0, {"id": "n1", "agent": "a"}],
        "edges": [edge],
    }
    if where == "node":
        n0["constraints"] = [entry]
    elif where == "edge":
        edge["constraints"] = [entry]
    else:
        task["goal"] = [entry]
    return task


def parsed(cls: type[Constraint]) -> Constraint:
    """The constraint a type's minimal entry parses to (on an edge if edge-only)."""
    entry, n_actors = minimal_entry(cls)
    where = "edge" if cls.edge_only else "node"
    graph = load_task(task_with(entry, where, n_actors))
    return (graph.edges[0] if where == "edge" else graph.nodes["n0"]).constraints[0]


@pytest.mark.parametrize("name", TYPES)
def test_every_type_parses_from_a_minimal_entry(name: str) -> None:
    cls = CONSTRAINT_TYPES[name]
    c = parsed(cls)
    assert type(c) is cls and c.type_name == name
    entry, _ = minimal_entry(cls)
    for arg in cls.args:
        if arg.name in entry:
            got = getattr(c, arg.target)
            want = np.asarray(entry[arg.name], float) if arg.kind == "vec3" else entry[arg.name]
            assert np.array_equal(got, want), (arg.name, got, want)


@pytest.mark.parametrize("name", TYPES)
def test_goal_takes_exactly_the_types_that_read_no_agent(name: str) -> None:
    cls = CONSTRAINT_TYPES[name]
    entry, n_actors = minimal_entry(cls)
    if not cls.agent_only:
        assert type(load_task(task_with(entry, "goal", n_actors)).goal[0]) is cls
        return
    with pytest.raises(TaskFileError, match=f"`{name}` reads an agent"):
        load_task(task_with(entry, "goal", n_actors))


@pytest.mark.parametrize("name", [n for n, c in CONSTRAINT_TYPES.items() if c.edge_only])
def test_edge_only_types_are_refused_at_nodes(name: str) -> None:
    entry, n_actors = minimal_entry(CONSTRAINT_TYPES[name])
    with pytest.raises(TaskFileError, match=f"`{name}` is an edge constraint"):
        load_task(task_with(entry, "node", n_actors))


def _fd_jacobian(c: Constraint, z: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central finite differences of ``c.value`` at ``z``, shape ``(rows, size)``."""
    cols = [(c.value(z + h * e) - c.value(z - h * e)) / (2 * h) for e in np.eye(c.size)]
    return np.array(cols).T.reshape(c.rows, c.size)


AFFINE_CASES = [
    pytest.param(lambda n=n: parsed(CONSTRAINT_TYPES[n]), id=n) for n in CONSTRAINT_TYPES
]
AFFINE_CASES.append(pytest.param(lambda: Reach(base=np.array([0.1, 0.0, 0.0])), id="reach"))


@pytest.mark.parametrize("make", AFFINE_CASES)
def test_affine_flag_matches_finite_differences(make) -> None:
    c: Constraint = make()
    if c.rows == 0:  # nothing to linearise (release): the flag is moot
        assert c.jacobian(np.zeros(c.size)).shape == (0, c.size)
        return
    rng = np.random.default_rng(0)
    points = [rng.normal(size=c.size) for _ in range(5)]
    fds = [_fd_jacobian(c, z) for z in points]
    for z, fd in zip(points, fds, strict=True):
        np.testing.assert_allclose(c.jacobian(z), fd, atol=1e-6)
    constant = all(np.allclose(fd, fds[0], atol=1e-6) for fd in fds)
    assert constant == is_affine(c), f"{c!r}: affine={is_affine(c)}, constant Jacobian={constant}"


def test_affine_set_is_what_the_sqp_linearised_before() -> None:
    # waypoint_sqp evaluates these rows once as A w + b; changing the set changes its iterates
    affine = {c for c in [*CONSTRAINT_TYPES.values(), Reach] if is_affine(c)}
    assert affine == {Grasp, At, Above, Height, Tilt}


def test_affine_is_not_inherited_by_an_unregistered_subclass() -> None:
    @dataclasses.dataclass(repr=False)
    class Bent(Height):
        def value(self, z: np.ndarray) -> np.ndarray:
            return np.array([self.min - z[2] ** 2])

    assert is_affine(Height) and not is_affine(Bent("p"))


@pytest.mark.parametrize("raw", [{"type": "near", "keypoint": "p"}, {"keypoint": "p"}])
def test_unknown_or_missing_type_lists_every_valid_type(raw: dict[str, Any]) -> None:
    with pytest.raises(TaskFileError) as err:
        load_task(task_with(raw, "node"))
    msg = str(err.value)
    assert "nodes[0] (n0).constraints[0]" in msg, msg
    if "type" in raw:
        assert "unknown constraint type 'near'" in msg, msg
    assert choices(CONSTRAINT_TYPES) in msg, msg


@pytest.mark.parametrize("name", TYPES)
def test_unknown_argument_lists_the_type_s_arguments(name: str) -> None:
    cls = CONSTRAINT_TYPES[name]
    entry, n_actors = minimal_entry(cls)
    where = "edge" if cls.edge_only else "node"
    with pytest.raises(TaskFileError) as err:
        load_task(task_with({**entry, "colour": "red"}, where, n_actors))
    msg = str(err.value)
    valid = choices([a.name for a in cls.args] + ["type"])
    assert f"({name})" in msg and "unknown key(s) colour" in msg and valid in msg, msg


@pytest.mark.parametrize("name", TYPES)
def test_missing_required_argument_is_named(name: str) -> None:
    cls = CONSTRAINT_TYPES[name]
    entry, n_actors = minimal_entry(cls)
    where = "edge" if cls.edge_only else "node"
    for key in [a.name for a in cls.args if a.required]:
        raw = {k: v for k, v in entry.items() if k != key}
        with pytest.raises(TaskFileError, match=rf"\({name}\): missing key\(s\): {key}"):
            load_task(task_with(raw, where, n_actors))


def test_table_has_every_type_and_argument() -> None:
    table = constraint_table()
    rows = {line.split(" | ")[0].strip("| `"): line for line in table.splitlines()[2:]}
    assert list(rows) == list(CONSTRAINT_TYPES)
    for name, cls in CONSTRAINT_TYPES.items():
        assert all(f"`{a.name}`" in rows[name] for a in cls.args), rows[name]
        assert cls.summary in rows[name]


def test_docs_table_is_the_rendered_registry() -> None:
    if not DOCS.is_file():
        pytest.skip("docs/task-files.md is not written yet (the docs are written concurrently)")
    text = DOCS.read_text()
    if START not in text or END not in text:
        pytest.skip(f"docs/task-files.md has no {START} ... {END} markers yet")
    inner = text.split(START, 1)[1].split(END, 1)[0]
    assert inner.strip() == constraint_table().strip(), (
        "docs/task-files.md's constraint table is stale: paste constraint_table() between "
        "the markers"
    )


def test_register_refuses_an_incomplete_declaration() -> None:
    @dataclasses.dataclass(repr=False)
    class Vague(Constraint):
        type_name: ClassVar[str] = "vague"
        name: str = "p"

        def value(self, z: np.ndarray) -> np.ndarray:
            return np.zeros(0)

        def jacobian(self, z: np.ndarray) -> np.ndarray:
            return np.zeros((0, 0))

    with pytest.raises(TypeError, match="does not declare summary, args, affine"):
        register(Vague)
    assert "vague" not in CONSTRAINT_TYPES


def test_register_refuses_a_taken_type_name_and_a_fieldless_argument() -> None:
    @dataclasses.dataclass(repr=False)
    class Clash(At):
        type_name: ClassVar[str] = "at"
        summary: ClassVar[str] = "another at"
        args: ClassVar[tuple[Arg, ...]] = ()
        affine: ClassVar[bool] = True

    with pytest.raises(ValueError, match="'at' is already registered by At"):
        register(Clash)

    @dataclasses.dataclass(repr=False)
    class Loose(At):
        type_name: ClassVar[str] = "loose"
        summary: ClassVar[str] = "at, loosely"
        args: ClassVar[tuple[Arg, ...]] = (Arg("slack", "positive", "slack [m]"),)
        affine: ClassVar[bool] = True

    with pytest.raises(TypeError, match="argument 'slack' sets no field 'slack'"):
        register(Loose)
    assert CONSTRAINT_TYPES["at"] is At and "loose" not in CONSTRAINT_TYPES


def test_a_registered_type_is_a_task_file_type() -> None:
    @dataclasses.dataclass(repr=False)
    class Low(Constraint):
        """Keypoint height at most ``max`` [m]: ``phi = p_z - max``."""

        type_name: ClassVar[str] = "low"
        summary: ClassVar[str] = "keypoint z <= max"
        args: ClassVar[tuple[Arg, ...]] = (
            Arg("keypoint", "keypoint", "the keypoint", required=True, field="keypoint_name"),
            Arg("max", "number", "greatest height [m]", required=True),
        )
        affine: ClassVar[bool] = True
        keypoint_name: str
        max: float = 0.0

        def __post_init__(self) -> None:
            self.operands = (keypoint(self.keypoint_name),)

        def value(self, z: np.ndarray) -> np.ndarray:
            return np.array([z[2] - self.max])

        def jacobian(self, z: np.ndarray) -> np.ndarray:
            return np.array([[0.0, 0.0, 1.0]])

    register(Low)
    try:
        c = load_task(task_with({"type": "low", "keypoint": "q", "max": 1}, "goal")).goal[0]
        assert isinstance(c, Low) and c.max == 1.0 and c.keypoint_name == "q"
        assert "| `low` | `keypoint`, `max` | keypoint z <= max |" in constraint_table()
    finally:
        del CONSTRAINT_TYPES["low"]


@pytest.mark.parametrize("name", ["distance", "tilt"])
def test_bounds_with_min_above_max_or_neither_are_refused(name: str) -> None:
    """``min > max`` is an empty range: refused, naming both; ``min == max`` is a range."""
    cls = CONSTRAINT_TYPES[name]
    entry, n_actors = minimal_entry(cls)
    entry.pop("min", None)
    entry.pop("max", None)
    with pytest.raises(TaskFileError, match=rf"\({name}\).*needs `min`, `max` or both"):
        load_task(task_with(entry, "node", n_actors))
    with pytest.raises(TaskFileError, match=rf"\({name}\).*min 0\.3 > max 0\.2"):
        load_task(task_with({**entry, "min": 0.3, "max": 0.2}, "node", n_actors))
    c = load_task(task_with({**entry, "min": 0.2, "max": 0.2}, "node", n_actors)).nodes["n0"]
    assert (c.constraints[0].min, c.constraints[0].max) == (0.2, 0.2)

"""Task graph files (``tasks/*.yaml``): loading and validation.

Every user-facing error about a task file is raised here as a
:class:`~goc_framework.errors.TaskFileError` naming the file and the offending entry.
The schema (keys in brackets are optional)::

    name: str
    agents: [{name, [base: [x, y, z]], [reach: float]}, ...]      # order = agent index
    [scene: {objects: {NAME: {kind, size, position, [jitter], [handle]}}}]
    keypoints: {NAME: {object: OBJ, [corner: [sx, sy] | offset: [x, y, z]]}
                | {position: [x, y, z]}}
    [subtasks: [NAME, ...]]                                        # rows of A
    nodes: [{id, subtask | agent | subtasks: [...] | agents: [...], [constraints: [...]]}]
    [edges: [{from, to, [constraints: [...]]}]]
    [goal: [constraint, ...]]                                      # keypoint-only; see below

A constraint is ``{type: TYPE, ARG: value, ...}``; the types, their arguments, which are
agent-only or edge-only, and how each is read come from the constraint registry
(:mod:`goc_framework.model.constraints.registry`), never from a table here.

When ``goal`` is absent, the goal is where every released keypoint ends up: the
keypoint-only constraints of its last release along the graph (:func:`default_goal`).

Files are read by :mod:`goc_framework.model.yaml_safe` (UTF-8, YAML 1.2 floats, no duplicate
keys, bounded size, nesting and aliases). Every name is a string, every number finite and of
magnitude at most :data:`~goc_framework.model.constraints.base.MAX_MAGNITUDE`, every
scene object has a ``position`` (and one of the shared kinds reads as the worlds read it),
every keypoint ``object`` is one of ``scene.objects`` when the task has them, every
``hold`` carries a keypoint its carrier has in hand, and a task larger than the planner
handles (:data:`MAX_TASK_NODES`, :data:`MAX_TASK_EDGES`, :data:`MAX_TASK_AGENTS`) is
refused; messages describe a bad value briefly (:func:`~goc_framework.model.yaml_safe.describe`)
and never expand it.
"""

from __future__ import annotations

import dataclasses
import errno
import logging
import stat
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from goc_framework.errors import ConfigError, TaskFileError, choices
from goc_framework.model.constraints import CONSTRAINT_TYPES, Arg, At, Constraint, Hold
from goc_framework.model.constraints.base import (
    ArgValueError,
    read_name,
    read_number,
    read_vec3,
)
from goc_framework.model.constraints.registry import arg_names, takes_kind
from goc_framework.model.graph import (
    ActorRef,
    Agent,
    Edge,
    GraphCycleError,
    KeypointSpec,
    Node,
    TaskGraph,
    first_unheld_hold,
    topological_order,
)
from goc_framework.model.scene import OBJECT_KINDS, SceneValueError, parse_object
from goc_framework.model.scene import check_values as check_scene_values
from goc_framework.model.yaml_safe import describe, load_yaml
from goc_framework.shipped import shipped_dir

log = logging.getLogger(__name__)

TOP_KEYS = {"name", "agents", "scene", "keypoints", "subtasks", "nodes", "edges", "goal"}
NODE_KEYS = {"id", "subtask", "agent", "subtasks", "agents", "constraints"}
EDGE_KEYS = {"from", "to", "constraints"}

MAX_TASK_NODES = 200
"""Most nodes of a task: the planner's first cycle (assignment search and waypoint solve)
takes about 40 s for 200 nodes and 20 agents, 150 s for 300 nodes and 530 s (2.2 GB) for
400 (docs/task-files.md, Limits); the largest shipped task has 40."""
MAX_TASK_EDGES = 2 * MAX_TASK_NODES
"""Most edges of a task (a generated stacking task has 0.83 per node)."""
MAX_TASK_AGENTS = 20
"""Most agents of a task."""
MAX_LISTED = 30
"""Most valid choices an error message lists (the rest are counted)."""

T = TypeVar("T")


class _Ctx:
    """Where we are in the file, for error messages."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, entry: str, message: str) -> TaskFileError:
        return TaskFileError(self.source, entry, message)


def builtin_task_dir() -> Path:
    """The shipped task files (top-level ``tasks/``; inside the package in a wheel)."""
    return shipped_dir("tasks")


def load_task(
    spec: str | Path | Mapping[str, Any],
    search_dirs: Sequence[Path] | None = None,
) -> TaskGraph:
    """Load and validate a task graph.

    Args:
        spec: A task name (``tasks/<name>.yaml`` in a search directory), a path to a YAML
            file, or an already-parsed mapping.
        search_dirs: Directories searched for task names; defaults to every registered
            task directory (:func:`registered_task_dirs`).

    Returns:
        The validated :class:`TaskGraph`.

    Raises:
        TaskFileError: The task cannot be found, parsed or validated.
    """
    if isinstance(spec, Mapping):
        return parse_task(spec, "<dict>")
    path = resolve_task_path(spec, search_dirs)
    data = load_yaml(path)
    if not isinstance(data, Mapping):
        raise TaskFileError(str(path), "", "the file must hold a mapping at the top level")
    return parse_task(data, str(path))


def registered_task_dirs() -> list[Path]:
    """Directories of task files registered under the ``goc_framework.tasks`` entry points.

    Each entry point names a callable returning a directory (a package that ships task
    graphs); one that fails is skipped with a warning.
    """
    from goc_framework import registry

    dirs = []
    for name, ep in registry.available("tasks").items():
        try:
            dirs.append(Path(registry.load_entry_point(ep)()))
        except Exception as exc:  # a broken plugin must not break the others
            log.warning("task plugin %r (%s) fails to load: %s", name, ep.value, exc)
    return dirs or [builtin_task_dir()]


def resolve_task_path(spec: str | Path, search_dirs: Sequence[Path] | None = None) -> Path:
    """Resolve a task name or path to an existing YAML file.

    Raises:
        TaskFileError: Nothing matches (the message lists the known task names), or the
            path cannot be looked up (a name too long, a NUL byte).
    """
    try:
        return _resolve(spec, search_dirs)
    except (OSError, ValueError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise TaskFileError(str(spec)[:200], "", f"cannot be looked up: {reason}") from None


def _resolve(spec: str | Path, search_dirs: Sequence[Path] | None) -> Path:
    path = Path(spec).expanduser()
    if path.suffix in {".yaml", ".yml"} or path.exists():
        if path.is_file():
            return path
        raise TaskFileError(str(path), "", _not_a_task_file(path))
    dirs = list(search_dirs) if search_dirs is not None else registered_task_dirs()
    for d in dirs:
        for suffix in (".yaml", ".yml"):
            if (d / f"{spec}{suffix}").is_file():
                return d / f"{spec}{suffix}"
    known = [p.stem for d in dirs if d.is_dir() for p in d.glob("*.y*ml")]
    raise TaskFileError(str(spec), "", f"unknown task; valid tasks: {choices(known)}")


def _not_a_task_file(path: Path) -> str:
    """Why ``path`` (not a regular file) is no task file: missing, or what it is instead."""
    try:
        mode = path.stat().st_mode
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return "a loop of symbolic links, not a task file"
        return "a symbolic link to nothing" if path.is_symlink() else "no such task file"
    kinds = (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    )
    kind = next((name for test, name in kinds if test(mode)), "not a regular file")
    return f"{kind}, not a task file (a task file is a regular YAML file)"


def parse_task(data: Mapping[str, Any], source: str = "<dict>") -> TaskGraph:
    """Validate a parsed task mapping and build its :class:`TaskGraph`.

    Raises:
        TaskFileError: On the first invalid entry.
    """
    ctx = _Ctx(source)
    _check_keys(ctx, "", data, required={"name", "agents", "keypoints", "nodes"}, allowed=TOP_KEYS)
    name = _name(ctx, "name", data["name"], "task name")
    agents = _parse_agents(ctx, data["agents"])
    keypoints = _parse_keypoints(ctx, data["keypoints"])
    subtasks = _parse_subtasks(ctx, data.get("subtasks") or [])
    scene = data.get("scene") or {}
    if not isinstance(scene, Mapping):
        raise ctx.fail("scene", f"must be a mapping, got {describe(scene)}")
    _check_scene(ctx, scene)
    _check_keypoint_objects(ctx, keypoints, scene)
    names = _Names(agents={a.name for a in agents}, subtasks=set(subtasks), keypoints=keypoints)
    nodes = _parse_nodes(ctx, data["nodes"], names)
    edges = _parse_edges(ctx, data.get("edges") or [], nodes, names)
    try:
        order = topological_order(list(nodes), [(e.source, e.target) for e in edges])
    except GraphCycleError as exc:
        raise ctx.fail("edges", f"the graph has a {exc}") from None
    _check_holds(ctx, nodes, edges, keypoints, order)
    goal = _parse_goal(ctx, data.get("goal"), nodes, names, order)
    task = TaskGraph(
        name=name,
        agents=agents,
        keypoints=keypoints,
        subtasks=subtasks,
        nodes=nodes,
        edges=tuple(edges),
        scene=dict(scene),
        goal=goal,
        source=source,
    )
    _check_reachable(ctx, task)
    _check_size(ctx, task)
    return task


class _Names:
    """The names a constraint or node may refer to."""

    def __init__(self, agents: set[str], subtasks: set[str], keypoints: dict[str, KeypointSpec]):
        self.agents = agents
        self.subtasks = subtasks
        self.keypoints = keypoints


def _check_keys(ctx: _Ctx, entry: str, data: Any, required: set[str], allowed: set[str]) -> None:
    if not isinstance(data, Mapping):
        raise ctx.fail(entry or "<top>", f"must be a mapping, got {type(data).__name__}")
    missing = required - set(data)
    if missing:
        raise ctx.fail(entry or "<top>", f"missing key(s): {choices(missing)}")
    unknown = set(data) - allowed
    if unknown:
        raise ctx.fail(
            entry or "<top>",
            f"unknown key(s) {_valid(str(k)[:40] for k in unknown)}; valid: {choices(allowed)}",
        )


def _valid(names: Iterable[str]) -> str:
    """:func:`~goc_framework.errors.choices`, cut after :data:`MAX_LISTED` names."""
    listed = sorted(set(names))
    if len(listed) <= MAX_LISTED:
        return choices(listed)
    return f"{choices(listed[:MAX_LISTED])}, ... ({len(listed)} in all)"


def _read(ctx: _Ctx, entry: str, read: Callable[..., T], value: Any, *args: Any) -> T:
    """``read(value, *args)``, its :class:`ArgValueError` as this entry's task-file error."""
    try:
        return read(value, *args)
    except ArgValueError as exc:
        raise ctx.fail(entry, str(exc)) from None


def _name(ctx: _Ctx, entry: str, value: Any, what: str) -> str:
    """A name field: a string (``what`` says what it names)."""
    return _read(ctx, entry, read_name, value, what)


def _number(ctx: _Ctx, entry: str, value: Any, positive: bool = False) -> float:
    """A finite number of bounded magnitude (see :func:`read_number`)."""
    return _read(ctx, entry, read_number, value, positive)


def _vec3(ctx: _Ctx, entry: str, value: Any) -> np.ndarray:
    """``[x, y, z]`` of finite numbers of bounded magnitude (see :func:`read_vec3`)."""
    return _read(ctx, entry, read_vec3, value)


def _list(ctx: _Ctx, entry: str, value: Any) -> list[Any]:
    if not isinstance(value, list):
        raise ctx.fail(entry, f"must be a list, got {type(value).__name__}")
    return value


def _parse_agents(ctx: _Ctx, raw: Any) -> tuple[Agent, ...]:
    items = _list(ctx, "agents", raw)
    if not items:
        raise ctx.fail("agents", "at least one agent is required")
    agents: list[Agent] = []
    for i, a in enumerate(items):
        entry = f"agents[{i}]"
        _check_keys(ctx, entry, a, required={"name"}, allowed={"name", "base", "reach"})
        name = _name(ctx, f"{entry}.name", a["name"], "agent name")
        if any(b.name == name for b in agents):
            raise ctx.fail(f"{entry}.name", f"duplicate agent name {name!r}")
        base = _vec3(ctx, f"{entry}.base", a["base"]) if "base" in a else None
        reach = _number(ctx, f"{entry}.reach", a["reach"], positive=True) if "reach" in a else None
        if reach is not None and base is None:
            raise ctx.fail(entry, "`reach` needs a `base`")
        agents.append(Agent(name=name, base=base, reach=reach))
    return tuple(agents)


def _parse_keypoints(ctx: _Ctx, raw: Any) -> dict[str, KeypointSpec]:
    if not isinstance(raw, Mapping) or not raw:
        raise ctx.fail(
            "keypoints", "must be a non-empty mapping NAME: {object: ...} | {position: ...}"
        )
    out: dict[str, KeypointSpec] = {}
    for name, spec in raw.items():
        _name(ctx, "keypoints", name, "keypoint name")
        entry = f"keypoints.{name}"
        if not isinstance(spec, Mapping) or len(set(spec) & {"object", "position"}) != 1:
            raise ctx.fail(
                entry, "must have exactly one of `object: NAME` or `position: [x, y, z]`"
            )
        _check_keys(
            ctx, entry, spec, required=set(), allowed={"object", "position", "corner", "offset"}
        )
        needs = {"corner": "the cloth's `object: NAME`", "offset": "the body's `object: NAME`"}
        for key, what in needs.items():
            if key in spec and "object" not in spec:
                raise ctx.fail(f"{entry}.{key}", f"a `{key}` needs {what}")
        if "corner" in spec and "offset" in spec:
            raise ctx.fail(entry, "has both `corner` and `offset`; a keypoint takes one")
        if "object" in spec:
            corner = _corner(ctx, f"{entry}.corner", spec["corner"]) if "corner" in spec else None
            offset = _vec3(ctx, f"{entry}.offset", spec["offset"]) if "offset" in spec else None
            out[str(name)] = KeypointSpec(
                str(name),
                object=_name(ctx, f"{entry}.object", spec["object"], "object name"),
                corner=corner,
                offset=offset,
            )
        else:
            out[str(name)] = KeypointSpec(
                str(name), position=_vec3(ctx, f"{entry}.position", spec["position"])
            )
    return out


CORNERS = ((-1, -1), (-1, 1), (1, -1), (1, 1))
"""The valid ``corner`` values of a cloth keypoint: ``(sx, sy)`` world directions."""


def _corner(ctx: _Ctx, entry: str, value: Any) -> tuple[int, int]:
    """A cloth corner ``[sx, sy]`` with ``sx, sy`` in ``{-1, 1}``."""
    valid = choices(str(list(c)) for c in CORNERS)
    if (
        not isinstance(value, Sequence)
        or isinstance(value, str)
        or len(value) != 2
        or any(isinstance(v, bool) or v not in (-1, 1) for v in value)
    ):
        raise ctx.fail(
            entry, f"must be a cloth corner [sx, sy], got {describe(value)}; valid: {valid}"
        )
    return int(value[0]), int(value[1])


def _parse_subtasks(ctx: _Ctx, raw: Any) -> tuple[str, ...]:
    items = _list(ctx, "subtasks", raw)
    names = [_name(ctx, f"subtasks[{i}]", s, "subtask name") for i, s in enumerate(items)]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ctx.fail("subtasks", f"duplicate subtask(s): {choices(dup)}")
    return tuple(names)


def _parse_actors(
    ctx: _Ctx, entry: str, node: Mapping[str, Any], names: _Names
) -> tuple[ActorRef, ...]:
    given = [k for k in ("subtask", "agent", "subtasks", "agents") if k in node]
    if len(given) != 1:
        raise ctx.fail(
            entry, "name who acts with exactly one of `subtask`, `agent`, `subtasks`, `agents`"
        )
    key = given[0]
    kind = "subtask" if key.startswith("subtask") else "agent"
    raw = node[key] if key.endswith("s") else [node[key]]
    items = _list(ctx, f"{entry}.{key}", raw)
    if not items:
        raise ctx.fail(f"{entry}.{key}", "must not be empty")
    valid = names.subtasks if kind == "subtask" else names.agents
    refs = []
    for v in items:
        _name(ctx, f"{entry}.{key}", v, f"{kind} name")
        if v not in valid:
            raise ctx.fail(
                f"{entry}.{key}", f"unknown {kind} {describe(v)}; valid: {_valid(valid)}"
            )
        refs.append(ActorRef(kind, v))  # type: ignore[arg-type]
    if len(set(refs)) != len(refs):
        raise ctx.fail(f"{entry}.{key}", "lists the same actor twice")
    return tuple(refs)


def _parse_nodes(ctx: _Ctx, raw: Any, names: _Names) -> dict[str, Node]:
    items = _list(ctx, "nodes", raw)
    if not items:
        raise ctx.fail("nodes", "at least one node is required")
    nodes: dict[str, Node] = {}
    for i, n in enumerate(items):
        entry = f"nodes[{i}]"
        _check_keys(ctx, entry, n, required={"id"}, allowed=NODE_KEYS)
        node_id = _name(ctx, f"{entry}.id", n["id"], "node id")
        entry = f"nodes[{i}] ({node_id})"
        if node_id in nodes:
            raise ctx.fail(entry, f"duplicate node id {node_id!r}")
        actors = _parse_actors(ctx, entry, n, names)
        raw_cons = _list(ctx, f"{entry}.constraints", n.get("constraints") or [])
        cons = tuple(
            _parse_constraint(ctx, f"{entry}.constraints[{k}]", c, names, actors, where="node")
            for k, c in enumerate(raw_cons)
        )
        nodes[node_id] = Node(node_id, actors, cons)
    return nodes


def _parse_edges(ctx: _Ctx, raw: Any, nodes: dict[str, Node], names: _Names) -> list[Edge]:
    edges: list[Edge] = []
    seen: set[tuple[str, str]] = set()
    for i, e in enumerate(_list(ctx, "edges", raw)):
        entry = f"edges[{i}]"
        _check_keys(ctx, entry, e, required={"from", "to"}, allowed=EDGE_KEYS)
        a = _name(ctx, f"{entry}.from", e["from"], "node id")
        b = _name(ctx, f"{entry}.to", e["to"], "node id")
        for key, v in (("from", a), ("to", b)):
            if v not in nodes:
                raise ctx.fail(
                    f"{entry}.{key}", f"unknown node {describe(v)}; valid: {_valid(nodes)}"
                )
        entry = f"edges[{i}] ({a} -> {b})"
        if a == b:
            raise ctx.fail(entry, "an edge from a node to itself is a cycle")
        if (a, b) in seen:
            raise ctx.fail(entry, "duplicate edge")
        seen.add((a, b))
        actors = nodes[a].actors
        raw_cons = _list(ctx, f"{entry}.constraints", e.get("constraints") or [])
        cons = tuple(
            _parse_constraint(ctx, f"{entry}.constraints[{k}]", c, names, actors, where="edge")
            for k, c in enumerate(raw_cons)
        )
        cons = tuple(_hold_actor(ctx, entry, c, nodes[a], nodes[b]) for c in cons)
        edges.append(Edge(a, b, cons))
    return edges


def _hold_actor(ctx: _Ctx, entry: str, c: Constraint, source: Node, target: Node) -> Constraint:
    """Bind a ``hold`` to the first actor of the source that also acts at the target."""
    if not isinstance(c, Hold):
        return c
    shared = [i for i, r in enumerate(source.actors) if r in target.actors]
    if not shared:
        raise ctx.fail(
            entry, "a `hold` edge must join nodes that share an actor (subtask or agent)"
        )
    return dataclasses.replace(c, actor_index=shared[0])


def _parse_goal(
    ctx: _Ctx, raw: Any, nodes: dict[str, Node], names: _Names, order: Sequence[str]
) -> tuple[Constraint, ...]:
    if raw is None:
        return default_goal(nodes, order)
    items = _list(ctx, "goal", raw)
    return tuple(
        _parse_constraint(ctx, f"goal[{k}]", c, names, (), where="goal")
        for k, c in enumerate(items)
    )


def default_goal(nodes: Mapping[str, Node], order: Sequence[str]) -> tuple[Constraint, ...]:
    """The goal of a task file without ``goal``: where each released keypoint ends up.

    For every keypoint a ``release`` lets go of, its *last* release along the graph (the
    last releasing node in the topological ``order``) gives the keypoint-only constraints of
    that node; an earlier release of the same keypoint (a relay's hand-over spot, a swap's
    buffer) is a waypoint of the task, not part of its goal.

    Args:
        nodes: The task's nodes (their order in the file orders the goal's constraints).
        order: The nodes in topological order.

    Returns:
        The constraints of the last releasing nodes, in file order.
    """
    last: dict[str, str] = {}
    for v in order:
        for c in nodes[v].constraints:
            if c.gripper == "open":
                last[c.keypoints()[0]] = v
    final = set(last.values())
    return tuple(
        c
        for v, n in nodes.items()
        if v in final
        for c in n.constraints
        if not c.uses_agents() and c.rows > 0
    )


def _actor_index(ctx: _Ctx, entry: str, name: str, actors: tuple[ActorRef, ...]) -> int:
    labels = [r.name for r in actors]
    if name not in labels:
        raise ctx.fail(
            entry, f"unknown actor {describe(name)}; this node's actors: {choices(labels)}"
        )
    return labels.index(name)


def _parse_constraint(
    ctx: _Ctx,
    entry: str,
    raw: Any,
    names: _Names,
    actors: tuple[ActorRef, ...],
    where: str,
) -> Constraint:
    """Validate one constraint entry against its registered type and build it."""
    if not isinstance(raw, Mapping) or "type" not in raw:
        raise ctx.fail(
            entry, f"must be a mapping with a `type`; valid types: {choices(CONSTRAINT_TYPES)}"
        )
    kind = raw["type"]
    if not isinstance(kind, str) or kind not in CONSTRAINT_TYPES:
        what = (
            f"unknown constraint type {describe(kind)}"
            if isinstance(kind, str)
            else f"must be a constraint type (a string), got {describe(kind)}"
        )
        raise ctx.fail(f"{entry}.type", f"{what}; valid: {choices(CONSTRAINT_TYPES)}")
    cls = CONSTRAINT_TYPES[kind]
    entry = f"{entry} ({kind})"
    required, optional = arg_names(cls)
    _check_keys(
        ctx, entry, raw, required=required | {"type"}, allowed=required | optional | {"type"}
    )
    _check_place(ctx, entry, cls, where)
    if takes_kind(cls, "actor") and len(actors) > 1 and "actor" not in raw:
        raise ctx.fail(
            entry,
            "this node has several actors: say which with `actor:` "
            f"({choices(r.name for r in actors)})",
        )
    return _build(ctx, entry, cls, raw, names, actors)


def _check_place(ctx: _Ctx, entry: str, cls: type[Constraint], where: str) -> None:
    """Agent-only types may not be goals; edge-only types only sit on edges."""
    if where == "goal" and cls.agent_only:
        raise ctx.fail(
            entry, f"`{cls.type_name}` reads an agent; goal constraints may only read keypoints"
        )
    if cls.edge_only and where != "edge":
        raise ctx.fail(entry, f"`{cls.type_name}` is an edge constraint")


def _build(
    ctx: _Ctx,
    entry: str,
    cls: type[Constraint],
    raw: Mapping[str, Any],
    names: _Names,
    actors: tuple[ActorRef, ...],
) -> Constraint:
    """Read the given arguments by their kind, check the type's own rule, build it.

    Absent optional arguments leave the constraint's dataclass defaults.
    """
    given = [a for a in cls.args if a.name in raw]
    values = {
        a.name: _read_arg(ctx, f"{entry}.{a.name}", a, raw[a.name], names, actors) for a in given
    }
    problem = cls.check_entry(values, len(actors))
    if problem is not None:
        raise ctx.fail(entry, problem)
    return cls(**{a.target: values[a.name] for a in given})


def _read_arg(
    ctx: _Ctx, entry: str, arg: Arg, value: Any, names: _Names, actors: tuple[ActorRef, ...]
) -> Any:
    """One argument's value, read and checked as its kind says (:meth:`Arg.read`).

    Then names resolve: a keypoint name must be one of the file's keypoints (and is kept
    as given), actor names become the indices of the node's actors.
    """
    read = _read(ctx, entry, arg.read, value)
    match arg.kind:
        case "keypoint":
            if read not in names.keypoints:
                raise ctx.fail(
                    entry, f"unknown keypoint {describe(read)}; valid: {_valid(names.keypoints)}"
                )
            return read
        case "actor":
            return _actor_index(ctx, entry, read, actors)
        case "actors":
            return tuple(_actor_index(ctx, entry, name, actors) for name in read)
    return read


def _check_holds(
    ctx: _Ctx,
    nodes: dict[str, Node],
    edges: list[Edge],
    keypoints: dict[str, KeypointSpec],
    order: tuple[str, ...],
) -> None:
    """Every ``hold`` carries a keypoint its carrier has in hand at the edge's source.

    In hand: grasped there, or held along a ``hold`` edge into it by the same actor (a
    hold chain); see :func:`~goc_framework.model.graph.first_unheld_hold`.
    """
    bad = first_unheld_hold(nodes, edges, keypoints, order)
    if bad is None:
        return
    e = edges[bad.edge]
    held = choices(bad.in_hand) if bad.in_hand else "nothing"
    raise ctx.fail(
        f"edges[{bad.edge}] ({e.source} -> {e.target}).constraints[{bad.constraint}] "
        "(hold).keypoint",
        f"keypoint {bad.keypoint!r} is not in the hand of {bad.carrier.kind} "
        f"{bad.carrier.name!r} (who carries this edge) at {e.source!r}: grasp it there or "
        f"hold it along an edge into {e.source!r}; that hand holds {held} there",
    )


def _check_scene(ctx: _Ctx, scene: Mapping[str, Any]) -> None:
    """Names and numbers of ``scene``, and the objects of the kinds every world knows.

    Names and numbers: :func:`~goc_framework.model.scene.check_values`. Every object needs a
    ``position``; one of the shared kinds (``box``, ``cube``, ``cup``, or no ``kind``: a
    cube) is read as the worlds read it (:func:`~goc_framework.model.scene.parse_object`:
    a handle only on a cup, its ``side``, ...), so its error names the file too. Other kinds
    (the kinematic world's ``cloth``) are their world's to check.
    """
    try:
        check_scene_values(scene)
    except SceneValueError as exc:
        raise ctx.fail(exc.entry, exc.message) from None
    objects = scene.get("objects")
    if not isinstance(objects, Mapping):
        return
    for name, obj in objects.items():
        if "position" not in obj:
            raise ctx.fail(f"scene.objects.{name}", "missing key(s): position ([x, y, z] [m])")
        if obj.get("kind", "cube") in OBJECT_KINDS:
            try:
                parse_object(name, obj)
            except ConfigError as exc:
                raise ctx.fail("", str(exc)) from None


def _check_keypoint_objects(
    ctx: _Ctx, keypoints: Mapping[str, KeypointSpec], scene: Mapping[str, Any]
) -> None:
    """With ``scene.objects``, every keypoint's ``object`` is one of them.

    A task without ``scene.objects`` names objects its world brings (ManiSkill's own
    scenes), which are not checked here.
    """
    objects = scene.get("objects")
    if not isinstance(objects, Mapping):
        return
    for name, spec in keypoints.items():
        if spec.object is not None and spec.object not in objects:
            raise ctx.fail(
                f"keypoints.{name}.object",
                f"unknown object {describe(spec.object)}; valid (scene.objects): {_valid(objects)}",
            )


def _check_size(ctx: _Ctx, task: TaskGraph) -> None:
    """A valid task the planner cannot handle in reasonable time and memory is refused."""
    for entry, count, limit in (
        ("nodes", len(task.nodes), MAX_TASK_NODES),
        ("edges", len(task.edges), MAX_TASK_EDGES),
        ("agents", len(task.agents), MAX_TASK_AGENTS),
    ):
        if count > limit:
            raise ctx.fail(
                entry,
                f"{count} {entry}: more than the planner handles (at most {limit}; "
                "see Limits in docs/task-files.md)",
            )


def _check_reachable(ctx: _Ctx, task: TaskGraph) -> None:
    """Every fixed target an agent must bring a keypoint to lies in some agent's reach."""
    reachers = [
        (a.base, a.reach) for a in task.agents if a.base is not None and a.reach is not None
    ]
    if not reachers:
        return
    for node in task.nodes.values():
        for c in node.constraints:
            if not isinstance(c, At):
                continue
            spec = task.keypoints[c.target]
            if spec.position is None:
                continue
            point = spec.position + c.offset
            dist = min(float(np.linalg.norm(point - b)) - float(r) for b, r in reachers)
            if dist > c.tol:
                raise ctx.fail(
                    f"node {node.id}",
                    f"target {c.target!r}{' + offset' if np.any(c.offset) else ''} at "
                    f"{np.round(point, 3).tolist()} is out of every agent's reach "
                    f"(nearest by {dist:.3f} m)",
                )

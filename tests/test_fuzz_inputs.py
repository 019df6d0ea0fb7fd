"""Seeded fuzzing of what users give ``goc run``: every malformed input is clean bad input.

Every case here is invalid, so ``goc run env=kinematic ...`` must refuse it before the
episode's first cycle: exit status 2, one ``error:`` message that names the culprit (the
task file and the offending entry, or the override's key), no traceback and no Python
exception class leaking into the message. An episode that starts fails the case at once
(the planner's ``reset`` is replaced by a tripwire); a case that takes longer than
:data:`CASE_LIMIT_S` fails too (a hang).

The cases come from a fixed seed (:data:`SEED`, ``random.Random(SEED)``), so every run
checks the same ones; a failing case is named by its seed, its index and what was changed
(``task_cases(0)[17] invalid-utf8: ...``). Reproduce one with ``task_cases(0)[17]`` or
``override_cases(0)[17]``.

- Task files (:func:`task_cases`): mutations of shipped tasks (block stacking, pick and
  pour, cloth folding) along the documented schema (docs/task-files.md): a required key
  dropped, a list, mapping, string, bool or null where a number or a name belongs, NaN and
  infinities, out-of-range and huge numbers, unknown constraint types, references to
  unknown keypoints, agents, subtasks, objects, actors and nodes, duplicate ids and YAML
  keys, cycles and self-loops, misplaced constraints, holds of what is not in hand,
  targets out of reach, bad scene objects; and damage to the text: invalid UTF-8,
  truncation, tabs, unclosed quotes, undefined aliases, explicit tags that cannot read
  their scalar, huge integer literals, control characters.
- Overrides (:func:`override_cases`): strings, negative numbers, zero, NaN, infinities,
  huge counts, lists, mappings, booleans and null for the keys of ``planner.*``,
  ``solver.waypoint.*``, ``solver.timing.*``, ``solver.horizon.*``, ``disturbance.*``
  (``kind`` too), ``perception.*`` (``degraded``: its ``seed`` and ``source`` too),
  ``env.*`` (the kinematic world, its cameras too), ``seed``, ``max_time`` and the other
  top-level keys; ``tau_min > tau_max``; unknown config-group options and keys (with and
  without ``+``, top-level keys and disturbance parameters too), overrides that do not
  parse, interpolations that do not resolve, mandatory ``???``; a few sweeps (``goc run
  -m``) whose every job is bad input; and every bad override that once got through
  (:data:`FIXED_GAPS`).

Bad input that ``goc run`` does not refuse that way yet, where the fix lies outside the
files this module was written with, is listed in :data:`KNOWN_GAPS` (a strict xfail each)
and left out of the generated values (none at present).

Speed: one in-process ``goc run`` costs about 0.4 s on a 2-core machine (Hydra composes
the config three times), so every override case runs through the command line (a seeded
sample of the planner, solver and env keys, :data:`KEYS_PER_FAMILY`), every task-file
case through :func:`~goc_framework.model.task_file.load_task` (milliseconds; the command
line prints its :class:`~goc_framework.errors.TaskFileError` as ``error:`` and exits 2),
and a stratified sample of the task-file cases (mutation kinds by base task) through
``goc run`` as well: about 50 s in all. ``GOC_FUZZ_FULL=1`` runs every key and more
task files through the command line.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import importlib.metadata
import logging
import os
import random
import re
import signal
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml
from hydra.core.global_hydra import GlobalHydra

from goc_framework import TaskFileError, load_task, registry
from goc_framework.cli import hydra_configs, main
from goc_framework.experiments import run as run_module
from goc_framework.model.constraints import CONSTRAINT_TYPES
from goc_framework.model.task_file import builtin_task_dir
from goc_framework.model.yaml_safe import parse_yaml

SEED = 0
"""The seed of every generated case."""
BASES = ("block_stacking", "pick_and_pour", "cloth_folding")
"""Shipped tasks the task-file cases mutate."""
TASK_CASES_PER_BASE = 110
"""Task-file cases generated from each base task."""
FULL = os.environ.get("GOC_FUZZ_FULL", "") not in ("", "0")
"""``GOC_FUZZ_FULL=1``: every key of :data:`KEYS` and more task-file cases through ``goc run``
(about 75 s instead of 50 on a 2-core machine)."""
CLI_TASK_SAMPLE = 60 if FULL else 16
"""Task-file cases that also run through ``goc run`` (besides the world-checked ones)."""
KEYS_PER_FAMILY = {"planner": 14, "solver": 8, "env": 6}
"""Keys of these families the override cases set, a seeded sample (all with :data:`FULL`);
every other key of :data:`KEYS` is always set."""
CASE_LIMIT_S = 30.0
"""Longest one case may take before it counts as a hang [s] (each takes well under 1 s)."""
LEAKED = re.compile(
    r"Traceback|\b(ValueError|TypeError|KeyError|IndexError|AttributeError|OverflowError"
    r"|ZeroDivisionError|RuntimeError|AssertionError|RecursionError|UnicodeDecodeError"
    r"|NameError|OSError)\b"
)
"""What must not appear in a message: a traceback or a Python exception's class name."""

NAN = float("nan")
INF = float("inf")


@dataclass(frozen=True)
class Case:
    """One malformed input and what its message must name.

    Attributes:
        seed: The seed of the list it belongs to.
        index: Position in that list.
        kind: The mutation (``drop-required``, ``invalid-utf8``, ``override-value``...).
        what: What was changed, for the failure report.
        culprit: Groups of fragments: the message holds at least one of each group.
        task: The task file's bytes (task-file cases).
        overrides: The ``goc run`` arguments after ``env=kinematic`` (override cases).
        multirun: Run with ``-m``.
        names_file: The message names the task file (``False``: the world reads the
            entry, see :func:`test_scene_kinds_are_checked_by_the_world`).
    """

    seed: int
    index: int
    kind: str
    what: str
    culprit: tuple[tuple[str, ...], ...]
    task: bytes | None = None
    overrides: tuple[str, ...] = ()
    multirun: bool = False
    names_file: bool = True

    def label(self, family: str) -> str:
        """``task_cases(0)[17] invalid-utf8: <what>``."""
        return f"{family}({self.seed})[{self.index}] {self.kind}: {self.what}"


Culprit = tuple[tuple[str, ...], ...]
"""What a message must name: at least one fragment of each group."""
Made = tuple[bytes, str, Culprit]
"""A mutation's file bytes, what it changed and the culprit."""


def _all(*fragments: str) -> Culprit:
    """Every fragment must appear."""
    return tuple((f,) for f in fragments)


# --- task files ----------------------------------------------------------------------------

BAD_POSITIVE: list[Any] = [0, 0.0, -0.01, -1e6, NAN, INF, -INF, 1e6, 10**30, "small"]
BAD_POSITIVE += [[0.01], {"v": 0.01}, True, None]
BAD_NUMBER: list[Any] = [NAN, INF, -INF, 1e6, -1e9, 10**30, "high", [0.1], {"v": 1}, False]
BAD_NUMBER += [None]
BAD_VEC3: list[Any] = [[0.0, 0.0], [0, 0, 0, 0], [NAN, 0, 0], [0, INF, 0], [0, 0, -INF]]
BAD_VEC3 += [[1e6, 0, 0], [10**30, 0, 0], "0 0 0", 0.5, ["a", "b", "c"], {"x": 1}]
BAD_VEC3 += [[True, 0, 0], [], None]
BAD_NAME: list[Any] = [12, 1.5, ["x"], {"a": 1}, None, True]
NUMBER_KINDS = {"number": BAD_NUMBER, "positive": BAD_POSITIVE, "vec3": BAD_VEC3}


def _dump(data: Any) -> bytes:
    """A task mapping as YAML (block style, keys in order)."""
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True).encode()


def _where(fragments: tuple[str, ...]) -> str:
    """Fragments of an entry as one path, for the report."""
    return ".".join(fragments).replace("..", ".")


def _shown(value: Any) -> str:
    """A value for the report."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


class TaskFuzzer:
    """Seeded mutations of one shipped task file.

    Each ``m_*`` method returns ``(file bytes, what, culprit)``, or ``None`` where the base
    task has nothing to mutate that way.
    """

    def __init__(self, rng: random.Random, base: str) -> None:
        self.rng = rng
        self.base = base
        self.text = (builtin_task_dir() / f"{base}.yaml").read_text()
        self.data = parse_yaml(self.text)
        self.kind_done = False
        self.kinds: list[Callable[[], Made | None]] = [
            getattr(self, name) for name in sorted(dir(self)) if name.startswith("m_")
        ]

    # --- sites ---

    def fresh(self) -> dict[str, Any]:
        """A copy of the base task's data to mutate."""
        return copy.deepcopy(self.data)

    def constraint_sites(self, data: dict[str, Any]) -> list[tuple[str, str, str, dict[str, Any]]]:
        """``(entry, where, its own part, constraint)`` of every constraint.

        E.g. ``("nodes[1] (place_red).constraints[0]", "nodes[1]", "constraints[0]", c)``:
        the YAML loader names an entry ``nodes[1].constraints[0]``, the task file
        ``nodes[1] (place_red).constraints[0] (at)``; both hold the last two parts.
        """
        sites = []
        for i, n in enumerate(data["nodes"]):
            for k, c in enumerate(n.get("constraints") or []):
                label = f"nodes[{i}] ({n['id']}).constraints[{k}]"
                sites.append((label, f"nodes[{i}]", f"constraints[{k}]", c))
        for j, e in enumerate(data.get("edges") or []):
            for k, c in enumerate(e.get("constraints") or []):
                label = f"edges[{j}] ({e['from']} -> {e['to']}).constraints[{k}]"
                sites.append((label, f"edges[{j}]", f"constraints[{k}]", c))
        for k, c in enumerate(data.get("goal") or []):
            sites.append((f"goal[{k}]", "goal", f"goal[{k}]", c))
        return sites

    def number_sites(self, data: dict[str, Any]) -> list[tuple[Any, Any, str, tuple[str, ...]]]:
        """``(container, key, arg kind, fragments)`` of every number the schema reads."""
        sites: list[tuple[Any, Any, str, tuple[str, ...]]] = []
        for i, a in enumerate(data["agents"]):
            for key, kind in (("base", "vec3"), ("reach", "positive")):
                if key in a:
                    sites.append((a, key, kind, (f"agents[{i}].{key}",)))
        for name, kp in data["keypoints"].items():
            for key in ("position", "offset"):
                if key in kp:
                    sites.append((kp, key, "vec3", (f"keypoints.{name}.{key}",)))
        for _, short, own, c in self.constraint_sites(data):
            for arg in CONSTRAINT_TYPES[c["type"]].args:
                if arg.kind in NUMBER_KINDS:
                    sites.append((c, arg.name, arg.kind, (short, own, f".{arg.name}")))
        return sites

    def name_sites(self, data: dict[str, Any]) -> list[tuple[Any, Any, tuple[str, ...]]]:
        """``(container, key, fragments)`` of names read from the file."""
        sites: list[tuple[Any, Any, tuple[str, ...]]] = [(data, "name", ("name",))]
        for i, a in enumerate(data["agents"]):
            sites.append((a, "name", (f"agents[{i}].name",)))
        for i, n in enumerate(data["nodes"]):
            sites.append((n, "id", (f"nodes[{i}].id",)))
            for key in ("subtask", "agent"):
                if key in n:
                    sites.append((n, key, (f"nodes[{i}]", f".{key}")))
        for j, e in enumerate(data.get("edges") or []):
            for key in ("from", "to"):
                sites.append((e, key, (f"edges[{j}].{key}",)))
        for name, kp in data["keypoints"].items():
            if "object" in kp:
                sites.append((kp, "object", (f"keypoints.{name}.object",)))
        for _, short, own, c in self.constraint_sites(data):
            for arg in CONSTRAINT_TYPES[c["type"]].args:
                if arg.kind in ("keypoint", "actor") and arg.name in c:
                    sites.append((c, arg.name, (short, own, f".{arg.name}")))
        return sites

    def pick(self, items: list[Any]) -> Any:
        """One of ``items``, drawn from the seeded generator."""
        return items[self.rng.randrange(len(items))]

    # --- mutations of the parsed task ---

    def m_drop_required(self) -> Made | None:
        """A required key removed (top level, agent, node, edge, constraint, keypoint, object)."""
        data = self.fresh()
        choices: list[tuple[Any, Any, tuple[tuple[str, ...], ...]]] = [
            (data, key, _all("missing key(s)", key))
            for key in ("name", "agents", "keypoints", "nodes")
        ]
        choices += [(a, "name", _all(f"agents[{i}]", "name")) for i, a in enumerate(data["agents"])]
        for i, n in enumerate(data["nodes"]):
            choices.append((n, "id", _all(f"nodes[{i}]", "missing key(s): id")))
            who = next(k for k in ("subtask", "agent", "subtasks", "agents") if k in n)
            choices.append((n, who, _all(f"nodes[{i}] ({n['id']})", "exactly one of")))
        for j, e in enumerate(data.get("edges") or []):
            for key in ("from", "to"):
                choices.append((e, key, _all(f"edges[{j}]", f"missing key(s): {key}")))
        for label, _, _, c in self.constraint_sites(data):
            required = [a.name for a in CONSTRAINT_TYPES[c["type"]].args if a.required]
            choices.append((c, "type", _all(label, "`type`")))
            for arg in required:
                choices.append((c, arg, _all(label, f"missing key(s): {arg}")))
        for name, kp in data["keypoints"].items():
            key = "object" if "object" in kp else "position"
            if key == "position" or len(kp) == 1:
                choices.append((kp, key, _all(f"keypoints.{name}", "exactly one of")))
        for name, obj in ((data.get("scene") or {}).get("objects") or {}).items():
            choices.append((obj, "position", _all(f"scene.objects.{name}", "position")))
        container, key, culprit = self.pick(choices)
        del container[key]
        return _dump(data), f"dropped {key!r}", culprit

    def _number(self, pool: Callable[[str], list[Any]]) -> Made | None:
        """A number the schema reads set to one of ``pool(its kind)``."""
        data = self.fresh()
        container, key, kind, fragments = self.pick(self.number_sites(data))
        values = pool(kind)
        if not values:
            return None
        value = self.pick(values)
        container[key] = value
        return _dump(data), f"{_where(fragments)} = {_shown(value)}", _all(*fragments)

    def m_number_wrong_type(self) -> Made | None:
        """A string, list, mapping, bool or null where a number belongs."""

        def pool(kind: str) -> list[Any]:
            return [v for v in NUMBER_KINDS[kind] if not isinstance(v, int | float) or v is True]

        return self._number(pool)

    def m_number_non_finite(self) -> Made | None:
        """NaN or an infinity where a number belongs."""

        def pool(kind: str) -> list[Any]:
            if kind == "vec3":
                return [[NAN, 0, 0], [0, INF, 0], [0, 0, -INF]]
            return [NAN, INF, -INF]

        return self._number(pool)

    def m_number_out_of_range(self) -> Made | None:
        """Zero or a negative for a positive number, or a huge magnitude."""

        def pool(kind: str) -> list[Any]:
            if kind == "vec3":
                return [[1e6, 0, 0], [0, -101, 0], [10**30, 0, 0]]
            small = [0, -0.01, -1e-9] if kind == "positive" else []
            return [*small, 1e6, -1e9, 10**30, 101]

        return self._number(pool)

    def m_name_wrong_type(self) -> Made | None:
        """A number, list, mapping, bool or null where a name belongs."""
        data = self.fresh()
        container, key, fragments = self.pick(self.name_sites(data))
        value = self.pick(BAD_NAME)
        container[key] = value
        return _dump(data), f"{_where(fragments)} = {_shown(value)}", _all(*fragments)

    def m_unknown_reference(self) -> Made | None:
        """A name that names nothing: a keypoint, node, subtask, agent, actor, object."""
        data = self.fresh()
        ghost = f"ghost_{self.rng.randrange(1000)}"
        sites = [s for s in self.name_sites(data) if s[1] not in ("name", "id")]
        container, key, fragments = self.pick(sites)
        container[key] = ghost
        return _dump(data), f"{_where(fragments)} = {ghost!r}", _all(*fragments, f"'{ghost}'")

    def m_unknown_constraint_type(self) -> Made | None:
        """A constraint ``type`` that is not registered."""
        data = self.fresh()
        label, _, _, c = self.pick(self.constraint_sites(data))
        c["type"] = self.pick(["teleport", "Grasp", "at ", "hold_tight", ""])
        return (
            _dump(data),
            f"{label}.type = {c['type']!r}",
            _all(f"{label}.type", "unknown constraint type", "valid: "),
        )

    def m_unknown_key(self) -> Made | None:
        """A key the schema does not have, at the top level or in an entry."""
        data = self.fresh()
        key = self.pick(["colour", "Tol", "weight", "constraint"])
        label, _, _, c = self.pick(self.constraint_sites(data))
        i = self.rng.randrange(len(data["nodes"]))
        choices = [
            (data, "<top>"),
            (data["agents"][0], "agents[0]"),
            (data["nodes"][i], f"nodes[{i}]"),
            (c, label),
            (next(iter(data["keypoints"].values())), "keypoints."),
        ]
        container, where = self.pick(choices)
        container[key] = 1
        return _dump(data), f"{where}: {key}: 1", _all(where, f"unknown key(s) {key}")

    def m_bad_container(self) -> Made | None:
        """An empty or wrongly shaped list or mapping where the schema wants one."""
        data = self.fresh()
        n = self.rng.randrange(len(data["nodes"]))
        choices = [
            ("agents", [], ("agents", "at least one agent")),
            ("agents", {"left": {}}, ("agents", "must be a list")),
            ("nodes", [], ("nodes", "at least one node")),
            ("nodes", "grasp_red", ("nodes", "must be a list")),
            ("keypoints", {}, ("keypoints", "non-empty mapping")),
            ("keypoints", ["red"], ("keypoints", "non-empty mapping")),
            ("edges", {"from": "a"}, ("edges", "must be a list")),
            ("subtasks", "move", ("subtasks", "must be a list")),
            ("scene", ["cube"], ("scene", "must be a mapping")),
            ("goal", {"type": "at"}, ("goal", "must be a list")),
            (f"nodes[{n}].constraints", {"type": "grasp"}, (f"nodes[{n}]", "must be a list")),
        ]
        key, value, fragments = self.pick(choices)
        if key.startswith("nodes["):
            data["nodes"][n]["constraints"] = value
        else:
            data[key] = value
        return _dump(data), f"{key} = {_shown(value)}", _all(*fragments)

    def m_duplicate_id(self) -> Made | None:
        """A node id, agent, subtask or edge given twice."""
        data = self.fresh()
        choices = ["node"]
        if len(data["agents"]) > 1:
            choices.append("agent")
        if len(data.get("subtasks") or []) > 1:
            choices.append("subtask")
        if data.get("edges"):
            choices.append("edge")
        which = self.pick(choices)
        if which == "node":
            i = 1 + self.rng.randrange(len(data["nodes"]) - 1)
            dup = data["nodes"][self.rng.randrange(i)]["id"]
            data["nodes"][i]["id"] = dup
            return _dump(data), f"nodes[{i}].id = {dup!r}", _all(f"nodes[{i}]", "duplicate node id")
        if which == "agent":
            data["agents"][1]["name"] = data["agents"][0]["name"]
            return (
                _dump(data),
                "agents[1].name = agents[0].name",
                _all("agents[1].name", "duplicate"),
            )
        if which == "subtask":
            data["subtasks"][-1] = data["subtasks"][0]
            return _dump(data), "subtasks[-1] = subtasks[0]", _all("subtasks", "duplicate subtask")
        j = self.rng.randrange(len(data["edges"]))
        data["edges"].append(copy.deepcopy(data["edges"][j]))
        n = len(data["edges"]) - 1
        return _dump(data), f"edges[{n}] = edges[{j}]", _all(f"edges[{n}]", "duplicate edge")

    def m_cycle(self) -> Made | None:
        """An edge back to an ancestor, or from a node to itself."""
        data = self.fresh()
        edges = data.get("edges") or []
        if not edges or self.rng.random() < 0.25:
            v = self.pick(data["nodes"])["id"]
            data.setdefault("edges", []).append({"from": v, "to": v})
            n = len(data["edges"]) - 1
            return _dump(data), f"self-loop at {v!r}", _all(f"edges[{n}]", "to itself is a cycle")
        succ: dict[str, list[str]] = {}
        for e in edges:
            succ.setdefault(e["from"], []).append(e["to"])
        start = self.pick(edges)["from"]
        path, node = [start], start
        while succ.get(node) and self.rng.random() < 0.8:
            node = self.pick(succ[node])
            path.append(node)
        if len(path) < 2:
            path.append(succ[start][0])
        edges.append({"from": path[-1], "to": start})
        return _dump(data), f"back edge {path[-1]} -> {start}", _all("edges", "cycle")

    def m_misplaced_constraint(self) -> Made | None:
        """A ``hold`` on a node, or a gripper constraint in the goal."""
        data = self.fresh()
        kp = self.pick(list(data["keypoints"]))
        if self.rng.random() < 0.5:
            i = self.rng.randrange(len(data["nodes"]))
            node = data["nodes"][i]
            node.setdefault("constraints", []).append({"type": "hold", "keypoint": kp})
            return _dump(data), f"hold on nodes[{i}]", _all(f"nodes[{i}]", "is an edge constraint")
        kind = self.pick(["grasp", "release"])
        data["goal"] = [{"type": kind, "keypoint": kp}]
        return _dump(data), f"goal: {kind}", _all("goal[0]", "may only read keypoints")

    def m_hold_not_in_hand(self) -> Made | None:
        """A ``hold`` of a keypoint its carrier does not have in hand."""
        data = self.fresh()
        nodes = {n["id"]: n for n in data["nodes"]}
        objects = {k: kp.get("object") for k, kp in data["keypoints"].items()}
        sites = []
        for j, e in enumerate(data.get("edges") or []):
            for k, c in enumerate(e.get("constraints") or []):
                if c["type"] != "hold":
                    continue
                at_source = [
                    x["keypoint"]
                    for x in nodes[e["from"]].get("constraints") or []
                    if x["type"] == "grasp"
                ] + [
                    x["keypoint"]
                    for f in data["edges"]
                    if f["to"] == e["from"]
                    for x in f.get("constraints") or []
                    if x["type"] == "hold"
                ]
                in_hand = {objects[x] for x in at_source}
                others = [x for x, o in objects.items() if o is not None and o not in in_hand]
                if others:
                    sites.append((j, k, e, c, others))
        if not sites:
            return None
        j, k, e, c, others = self.pick(sites)
        c["keypoint"] = self.pick(others)
        label = f"edges[{j}] ({e['from']} -> {e['to']}).constraints[{k}] (hold).keypoint"
        return _dump(data), f"{label} = {c['keypoint']!r}", _all(label, "is not in the hand of")

    def m_out_of_reach(self) -> Made | None:
        """A fixed target moved out of every agent's reach."""
        data = self.fresh()
        if not all("reach" in a for a in data["agents"]):
            return None
        targets = sorted(
            {
                c["target"]
                for n in data["nodes"]
                for c in n.get("constraints") or []
                if c["type"] in ("at", "above") and "position" in data["keypoints"][c["target"]]
            }
        )
        if not targets:
            return None
        name = self.pick(targets)
        far = [self.pick([-1, 1]) * self.rng.uniform(3.0, 90.0) for _ in range(2)]
        data["keypoints"][name]["position"] = [*far, 0.02]
        return _dump(data), f"keypoints.{name} far away", _all(f"'{name}'", "out of every agent")

    def m_actor_missing(self) -> Made | None:
        """A constraint at a node of several actors without ``actor``."""
        data = self.fresh()
        sites = [
            (i, k, c)
            for i, n in enumerate(data["nodes"])
            if len(n.get("subtasks") or n.get("agents") or []) > 1
            for k, c in enumerate(n.get("constraints") or [])
            if "actor" in c
        ]
        if not sites:
            return None
        i, k, c = self.pick(sites)
        del c["actor"]
        return (
            _dump(data),
            f"nodes[{i}].constraints[{k}] without actor",
            _all(f"nodes[{i}]", f"constraints[{k}]", "several actors"),
        )

    def m_scene_object(self) -> Made | None:
        """A scene object with a bad kind, jitter, size or handle."""
        data = self.fresh()
        objects = (data.get("scene") or {}).get("objects") or {}
        rigid = [n for n, o in objects.items() if o.get("kind", "cube") != "cloth"]
        if not rigid:
            return None
        name = self.pick(rigid)
        obj = objects[name]
        choice = self.rng.randrange(4)
        where = f"scene.objects.{name}"
        if choice == 0:
            obj["kind"] = self.pick([3, ["cube"], None])
            return _dump(data), f"{where}.kind = {obj['kind']!r}", _all(f"{where}.kind")
        if choice == 1:
            obj["jitter"] = self.pick([-0.01, NAN, "wide"])
            return _dump(data), f"{where}.jitter = {obj['jitter']!r}", _all(f"{where}.jitter")
        if choice == 2 and obj.get("kind") != "cup":
            obj["handle"] = {"size": [0.1, 0.02, 0.03]}
            return (
                _dump(data),
                f"{where}.handle on a {obj.get('kind')}",
                _all(f"{where}.handle", "only a cup"),
            )
        obj["size"] = self.pick([0, -0.04, [0.04, 0.0, 0.04], [0.04, 0.04]])
        return _dump(data), f"{where}.size = {obj['size']!r}", _all(f"{where}.size")

    def m_unknown_object_kind(self) -> Made | None:
        """A kind no world knows: the world refuses it when it builds the scene (no file name).

        Once per base task: each of these runs through ``goc run``.
        """
        data = self.fresh()
        objects = (data.get("scene") or {}).get("objects") or {}
        if not objects or self.kind_done:
            return None
        self.kind_done = True
        name = self.pick(list(objects))
        objects[name]["kind"] = self.pick(["sphere", "Cube", "torus"])
        where = f"scene.objects.{name}.kind"
        return _dump(data), f"{where} = {objects[name]['kind']!r}", _all(where, "unknown kind")

    # --- damage to the text ---

    def m_invalid_utf8(self) -> Made | None:
        """Bytes that are not UTF-8, inserted between ASCII characters."""
        data = self.text.encode()
        spots = [i for i in range(1, len(data)) if data[i - 1] < 0x80 and data[i] < 0x80]
        at = self.pick(spots)
        junk = self.pick([b"\xff", b"\xfe\xfe", b"\xc3\x28", b"\x80", b"\xed\xa0\x80", b"\xf8\x88"])
        return data[:at] + junk + data[at:], f"{junk!r} at byte {at}", _all("not UTF-8")

    def m_truncated(self) -> Made | None:
        """The file cut before ``nodes:``, or inside a flow collection."""
        lines = self.text.splitlines(keepends=True)
        if self.rng.random() < 0.5:
            keys = [i for i, line in enumerate(lines) if re.match(r"[a-z]+:", line)]
            cut = self.pick([i for i in keys[1:] if i <= self._line_of("nodes:")])
            text = "".join(lines[:cut])
            return text.encode(), f"cut before line {cut + 1}", _all("missing key(s)", "nodes")
        spots = []
        for n, line in enumerate(lines):
            code = line.split("#", 1)[0]
            spots += [(n, i) for i, ch in enumerate(code) if ch in "[{"]
        n, i = self.pick(spots)
        text = "".join(lines[:n]) + lines[n][: i + 1 + self.rng.randrange(3)]
        return text.encode(), f"cut inside a flow collection, line {n + 1}", _all("not valid YAML")

    def _line_of(self, prefix: str) -> int:
        """Index of the first line of the base text that starts with ``prefix``."""
        return next(i for i, line in enumerate(self.text.splitlines()) if line.startswith(prefix))

    def m_yaml_syntax(self) -> Made | None:
        """Text that is not YAML, or not a mapping at the top level."""
        lines = self.text.splitlines(keepends=True)
        choice = self.rng.randrange(7)
        if choice == 0:  # a tab where block indentation belongs
            block = [
                n for n, line in enumerate(lines) if re.match(r" +(- |[A-Za-z_]\w*:( |$))", line)
            ]
            n = self.pick(block)
            lines[n] = "\t" + lines[n].lstrip(" ")
            return "".join(lines).encode(), f"tab indentation, line {n + 1}", _all("not valid YAML")
        if choice == 1:
            text = self.text.replace(f"name: {self.base}", f'name: "{self.base}', 1)
            return text.encode(), "unclosed quote", _all("not valid YAML")
        if choice == 2:
            text = self.text.replace(f"name: {self.base}", f"name: {self.base}: again", 1)
            return text.encode(), "mapping value in a scalar", _all("not valid YAML")
        if choice == 3:
            text = self.text.replace(f"name: {self.base}", "name: *nowhere", 1)
            return text.encode(), "undefined alias", _all("not valid YAML", "undefined alias")
        if choice == 4:
            char = self.pick(["\x00", "\x07", "\x1b", "\ufffe"])
            at = self.rng.randrange(len(self.text))
            text = self.text[:at] + char + self.text[at:]
            return text.encode(), f"control character {char!r} at {at}", _all("not valid YAML")
        if choice == 5:
            text = self.text + self.pick(["---\nname: again\n", "%YAML 9.9\n", "- stray\n"])
            return text.encode(), "a second document or a stray item", _all("not valid YAML")
        text = self.pick(["", "# only a comment\n", "- a\n- b\n", "just a scalar\n"])
        return text.encode(), f"top level {text!r}", _all("a mapping at the top level")

    def m_tagged_scalar(self) -> Made | None:
        """A number replaced by an explicit tag its scalar cannot be read as."""
        numbers = list(re.finditer(r"(?<=: )-?\d+\.\d+(?=[,}\]\n])", self.text))
        m = self.pick(numbers)
        tag, fragment = self.pick(
            [
                ("!!int abc", "cannot read 'abc' as !!int"),
                ("!!float x", "cannot read 'x' as !!float"),
                ("!!bool maybe", "as !!bool"),
                ("!!timestamp soon", "as !!timestamp"),
                ("2001-13-45", "as !!timestamp"),
                ("!!python/object:os.system x", "not valid YAML"),
                ("!local 1", "not valid YAML"),
            ]
        )
        text = self.text[: m.start()] + tag + self.text[m.end() :]
        line = self.text.count("\n", 0, m.start()) + 1
        return text.encode(), f"{tag!r} at line {line}", _all(fragment)

    def m_huge_literal(self) -> Made | None:
        """A number replaced by an integer literal of 31 to 5000 digits."""
        numbers = list(re.finditer(r"(?<=: )-?\d+\.\d+(?=[,}\]\n])", self.text))
        m = self.pick(numbers)
        literal = self.pick(["1" + "0" * 400, "1" + "0" * 5000, "0x" + "f" * 5000, "-" + "9" * 30])
        text = self.text[: m.start()] + literal + self.text[m.end() :]
        line = self.text.count("\n", 0, m.start()) + 1
        return (
            text.encode(),
            f"{len(literal)}-character integer at line {line}",
            _all(f"(line {line})"),
        )

    def m_duplicate_yaml_key(self) -> Made | None:
        """A ``key: value`` line of the block-style file given twice."""
        data = self.fresh()
        lines = _dump(data).decode().splitlines(keepends=True)
        keyed = [
            (n, m.group(2))
            for n, line in enumerate(lines)
            if (m := re.match(r"( *)([A-Za-z_]\w*): \S", line))
            and not line.lstrip().startswith("-")
        ]
        n, key = self.pick(keyed)
        lines.insert(n + 1, lines[n])
        return (
            "".join(lines).encode(),
            f"{key!r} twice at line {n + 2}",
            _all(f"duplicate key '{key}' at line {n + 2}"),
        )


@functools.cache
def task_cases(seed: int = SEED) -> list[Case]:
    """The task-file cases: :data:`TASK_CASES_PER_BASE` mutations of each of :data:`BASES`.

    Mutation kinds take turns, so each base gets each kind that applies to it. (Cached:
    callers must not change the list.)
    """
    rng = random.Random(seed)
    cases: list[Case] = []
    for base in BASES:
        fuzzer = TaskFuzzer(rng, base)
        turn = 0
        while sum(c.what.startswith(f"{base}: ") for c in cases) < TASK_CASES_PER_BASE:
            mutate = fuzzer.kinds[turn % len(fuzzer.kinds)]
            turn += 1
            made = mutate()
            if made is None:
                continue
            text, what, culprit = made
            kind = mutate.__name__[2:].replace("_", "-")
            cases.append(
                Case(
                    seed,
                    len(cases),
                    kind,
                    f"{base}: {what}",
                    culprit,
                    task=text,
                    names_file=kind != "unknown-object-kind",
                )
            )
    return cases


# --- overrides -----------------------------------------------------------------------------

POOLS = {
    "positive": ["abc", "0", "-1", "-0.5", "nan", "inf", "-inf", "[1,2]", "{a:1}", "true", "null"],
    "nonneg": ["abc", "-1", "-1e-6", "nan", "inf", "-inf", "[0.1]", "{a:1}", "false", "null"],
    "optional_nonneg": ["abc", "-1", "-1e-6", "nan", "inf", "-inf", "[0.1]", "{a:1}", "false"],
    "nonneg_or_inf": ["abc", "-1", "-1e-6", "nan", "-inf", "[0.1]", "{a:1}", "false", "null"],
    "positive_or_null": ["abc", "0", "-1", "nan", "inf", "-inf", "[1,2]", "{a:1}", "true"],
    "unit": ["-0.1", "1.5", "nan", "inf", "-inf", "abc", "true", "null", "[0.5]"],
    "degraded": [
        *("abc", "-1", "-1e-6", "nan", "inf", "-inf", "true", "false", "null", "[0.1]"),
        "{a:1}",
    ],
    "degraded_unit": ["-0.1", "1.5", "nan", "2", "inf", "abc", "true", "null", "[0.5]"],
    "count": ["abc", "0", "-3", "1.5", "nan", "inf", "[1]", "true", "null", "1e400"],
    "bounded_count": [
        *("abc", "0", "-3", "1.5", "nan", "inf", "[1]", "true", "null", "1e400"),
        *("100000000", "10001"),
    ],
    "number": ["abc", "nan", "[1]", "{a:1}", "true", "null"],
    "finite": ["abc", "nan", "inf", "-inf", "[0]", "true", "null"],
    "flag": ["maybe", "1", "0", "yes", "null", "[true]"],
    "flag_or_null": ["maybe", "1", "0", "yes", "[true]"],
    "choice": ["nope", "1", "null", "[model]"],
    "vector4": [
        *("[1,2]", "[1,2,3]", "[1,2,3,0]", "[1,2,3,-1]", "[1,2,3,nan]", "[1,2,3,inf]"),
        *("abc", "1", "[a,b,c,d]", "null"),
    ],
    "seed": ["-1", "abc", "1.5", "true", "nan", "inf", "[0]", "null", "1e400", "-0.5"],
    "node": ["nope", "[grasp]", "5", "{a:1}"],
    "task": ["null", "[a]", "5", "{a:1}"],
}
"""Bad values (override text) by what a key takes."""

PLANNER = {
    **dict.fromkeys(
        ["cutoff", "horizon_dt", "accel_weight", "tau_min", "tau_max", "plan_tol_scale"],
        "positive",
    ),
    **dict.fromkeys(
        ["turn_speed", "min_distance", "clearance", "horizon_accel_weight", "sync_gap"], "nonneg"
    ),
    **dict.fromkeys(
        ["horizon_steps", "reassign_period", "infeasible_patience", "solve_top"], "bounded_count"
    ),
    **dict.fromkeys(["epsilon", "backtrack_epsilon", "approach_height", "balance"], "nonneg"),
    **dict.fromkeys(["max_keypoint_age", "grasp_settle"], "nonneg_or_inf"),
    "z_min": "finite",
    "theta_scale": "positive",
    "hysteresis": "unit",
    "cycle_budget": "positive_or_null",
    "return_home": "flag",
    "assignment": "choice",
    "v_max": "vector4",
    "a_max": "vector4",
}
"""GoC-MPC's options (``CycleOptions``) by what they take (their ranges: the docstring of
:class:`~goc_framework.mpc.options.CycleOptions`)."""

KEYS: list[tuple[str, str, tuple[str, ...]]] = [
    *((f"planner.{k}", kind, ()) for k, kind in PLANNER.items()),
    ("solver.waypoint.max_iter", "count", ()),
    ("solver.waypoint.tol", "positive", ()),
    ("solver.waypoint.feas_tol", "positive", ()),
    ("solver.waypoint.qp", "choice", ()),
    ("solver.waypoint.hessian", "choice", ()),
    ("solver.waypoint.stall_exit", "flag", ()),
    ("solver.timing.tol", "positive", ()),
    ("solver.timing.max_iter", "count", ()),
    ("solver.timing.feas_tol", "positive", ()),
    ("solver.timing.max_line_search", "count", ()),
    ("solver.horizon.eps_abs", "positive", ()),
    ("solver.horizon.eps_rel", "nonneg", ()),
    ("solver.horizon.max_iter", "count", ()),
    ("solver.horizon.verbose", "flag", ()),
    ("env.control_dt", "positive", ()),
    ("env.grasp_radius", "positive", ()),
    ("env.v_max", "vector4", ()),
    ("env.a_max", "vector4", ()),
    ("env.table_height", "finite", ()),
    ("env.home_height", "finite", ()),
    ("env.home_inset", "nonneg", ()),
    ("env.cameras", "flag_or_null", ()),
    ("env.camera_size", "bounded_count", ()),
    ("env.num_cameras", "bounded_count", ()),
    ("env.cloth_substeps", "bounded_count", ()),
    ("env.cloth_sweeps", "bounded_count", ()),
    ("perception.noise", "degraded", ("perception=degraded",)),
    ("perception.latency", "degraded", ("perception=degraded",)),
    ("perception.dropout", "degraded_unit", ("perception=degraded",)),
    ("perception.frame_dropout", "degraded_unit", ("perception=degraded",)),
    ("perception.seed", "seed", ("perception=degraded",)),
    ("perception.source", "choice", ("perception=degraded",)),
    ("disturbance.kind", "choice", ("disturbance=knock_out",)),
    ("disturbance.delay", "nonneg", ("disturbance=knock_out",)),
    ("disturbance.after_node", "node", ("disturbance=knock_out",)),
    ("disturbance.at_time", "optional_nonneg", ("disturbance=move_object",)),  # null: unset
    ("seed", "seed", ()),
    ("max_time", "positive", ()),
    ("task", "task", ()),
    ("record_problems", "flag", ()),
    ("video", "flag", ()),
    ("skip_finished", "flag_or_null", ()),
    ("progress", "flag_or_null", ()),
]
"""``(key, what it takes, overrides it needs)`` of every key the override cases set."""

FIXED_GAPS: list[tuple[tuple[str, ...], Culprit]] = [
    (("env.control_dt=0",), _all("env.control_dt", "> 0")),
    (("env.cameras=maybe",), _all("env.cameras", "true, false or null")),
    (("planner.v_max=abc",), _all("planner.v_max", "4 positive numbers")),
    (("planner.theta_scale=-1",), _all("planner.theta_scale", "positive")),
    (("planner.tau_min=50",), _all("planner.tau_min", "planner.tau_max")),
    (("planner.horizon_steps=100000000",), _all("planner.horizon_steps", "[1, 10000]")),
    (("perception=degraded", "perception.noise=abc"), _all("perception.noise", ">= 0")),
    (("perception=degraded", "perception.noise=inf"), _all("perception.noise", ">= 0")),
    (("perception=degraded", "perception.seed=-1"), _all("perception.seed", ">= 0")),
    (("perception=degraded", "perception.source=nope"), _all("perception.source", "ground_truth")),
    (("disturbance=knock_out", "disturbance.kind=nope"), _all("disturbance.kind", "knock_out")),
    (("+max_tme=3",), _all("max_tme", "max_time")),
]
"""Bad overrides that ``goc run`` once let through (formerly :data:`KNOWN_GAPS`), with what
the message must name (the key and its range or choices): always among the override cases,
whatever the sample of keys (their values are in :data:`POOLS` too)."""

KNOWN_GAPS: list[tuple[tuple[str, ...], str, str]] = []
"""Bad overrides ``goc run`` does not yet refuse as this module asks, with the fix's place
(outside what this module's author could change): checked by
:func:`test_known_gaps_are_still_open`, which fails once one is fixed (then move it to
:data:`FIXED_GAPS`). None at present."""

GROUPS = ("env", "planner", "perception", "disturbance", "solver/waypoint", "solver/timing")
GROUPS += ("solver/horizon",)
UNKNOWN_KEYS = ("planner", "env", "solver.waypoint", "solver.timing", "solver.horizon")
UNKNOWN_KEYS += ("perception", "disturbance")
UNRESOLVED = ("${nope}", "${oc.env:GOC_FUZZ_UNSET_VARIABLE}", "???", "${planner.nope}")
UNPARSED = ("[", "(", "=1", "0,[", "{a:")


def _key_named(key: str) -> tuple[str, ...]:
    """What names ``key`` in a message: the full key (``env.control_dt``, not ``control_dt``)."""
    return (key,)


@functools.cache
def override_cases(seed: int = SEED) -> list[Case]:
    """The override cases: a bad value for every key of :data:`KEYS`, then the structural ones.

    (Cached: callers must not change the list.)
    """
    rng = random.Random(seed)
    cases: list[Case] = []

    def add(
        kind: str, overrides: tuple[str, ...], culprit: Culprit, multirun: bool = False
    ) -> None:
        cases.append(
            Case(
                seed,
                len(cases),
                kind,
                " ".join(overrides),
                culprit,
                overrides=overrides,
                multirun=multirun,
            )
        )

    chosen = list(KEYS)
    if not FULL:
        for family, count in KEYS_PER_FAMILY.items():
            members = [k for k in chosen if k[0].startswith(f"{family}.")]
            kept = set(rng.sample(members, count))
            chosen = [k for k in chosen if k not in members or k in kept]
    for key, takes, needs in chosen:
        value = rng.choice(POOLS[takes])
        add("override-value", (*needs, f"{key}={value}"), (_key_named(key),))
    for key, _, needs in rng.sample(KEYS, 5):
        value = rng.choice(UNRESOLVED)
        add("unresolved", (*needs, f"{key}={value}"), (_key_named(key),))
    for key, _, needs in rng.sample(KEYS, 4):
        value = rng.choice(UNPARSED)
        add("unparsed", (*needs, f"{key}={value}"), ((key,),))
    for group in GROUPS:
        name = f"nope{rng.randrange(100)}"
        add("unknown-option", (f"{group}={name}",), _all(f"{group}/{name}"))
    for n, prefix in enumerate(UNKNOWN_KEYS):
        name = f"nope{rng.randrange(100)}"
        needs = ("disturbance=knock_out",) if prefix == "disturbance" else ()
        add("unknown-config-key", (*needs, f"{prefix}.{name}=1"), _all(f"{prefix}.{name}"))
        if prefix != "perception" and (FULL or n % 2 == 0):  # ground_truth takes none
            add("unknown-config-key", (*needs, f"+{prefix}.{name}=1"), _all(name))
    for overrides, culprit in FIXED_GAPS:
        add("fixed-gap", overrides, culprit)
    name = f"nope{rng.randrange(100)}"
    add("unknown-top-level-key", (f"+{name}=1",), _all(f"'{name}'", "valid: ", "max_time"))
    add("unknown-top-level-key", (f"+{name}.x=1",), _all(f"'{name}'", "valid: "))
    name = f"nope{rng.randrange(100)}"
    add(
        "unknown-disturbance-param",
        ("disturbance=knock_out", f"+disturbance.params.{name}=1"),
        _all("disturbance.params", name, "valid: agent, displacement"),
    )
    add("cross-key", ("planner.tau_min=2", "planner.tau_max=1"), _all("tau_min", "tau_max"))
    add("existing-key", ("+seed=1",), _all("'seed'"))
    add("existing-key", ("~seed=5",), _all("'seed'"))
    add("existing-key", ("seed=0,1",), _all("seed=0,1"))
    for key, takes, needs in rng.sample([k for k in KEYS if k[1] in ("seed", "count")], 2):
        bad = [v for v in POOLS[takes] if not re.search(r"[\[\]{},]", v)]
        values = ",".join(rng.sample(bad, 2))
        add("multirun-values", (*needs, f"{key}={values}"), (_key_named(key),), multirun=True)
    name = f"nope{rng.randrange(100)}"
    add("multirun-option", (f"env=kinematic,{name}",), _all("sweep job 1", f"env/{name}"), True)
    add("multirun-key", ("seed=0,1", f"planner.{name}=1,2"), _all("sweep job 0", name), True)
    return cases


# --- running a case ------------------------------------------------------------------------


class EpisodeStarted(BaseException):
    """The planner was reset: the case got past validation (a BaseException: nothing
    between the planner and the test catches it)."""


class CaseTimeout(BaseException):
    """The case ran for longer than :data:`CASE_LIMIT_S`."""


@pytest.fixture
def tripwire(monkeypatch: pytest.MonkeyPatch) -> None:
    """The episode's planner ``reset`` raises :class:`EpisodeStarted`."""
    real = run_module.run_episode

    def guarded(world: Any, perception: Any, planner: Any, *args: Any, **kwargs: Any) -> Any:
        def refuse(*_: Any, **__: Any) -> None:
            raise EpisodeStarted

        planner.reset = refuse
        return real(world, perception, planner, *args, **kwargs)

    monkeypatch.setattr(run_module, "run_episode", guarded)


@pytest.fixture
def scanned_once(monkeypatch: pytest.MonkeyPatch) -> None:
    """Entry points read once for the whole test, not on every lookup (speed only).

    Each ``goc run`` looks plugins up about eight times, each a scan of every installed
    distribution (~10 ms); nothing is installed while the test runs, so one scan serves
    every case.
    """
    found = importlib.metadata.entry_points()

    def cached(**params: Any) -> Any:
        return found.select(**params) if params else found

    monkeypatch.setattr(registry, "entry_points", cached)
    monkeypatch.setattr(hydra_configs, "entry_points", cached)


@pytest.fixture
def clean_logging() -> Iterator[None]:
    """Hydra reconfigures the root logger on every run: restore it (and close its files)."""
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    for handler in root.handlers:
        if handler not in handlers:
            handler.close()
    root.handlers[:] = handlers
    root.setLevel(level)


@contextlib.contextmanager
def _limited(seconds: float) -> Iterator[None]:
    """Raise :class:`CaseTimeout` in the block after ``seconds`` (SIGALRM, main thread only)."""
    if (
        not hasattr(signal, "setitimer")
        or threading.current_thread() is not threading.main_thread()
    ):
        yield
        return

    def fire(*_: Any) -> None:
        raise CaseTimeout

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int | str, str]:
    """``goc ARGS`` in-process: ``(exit status, stderr)``; a tripwire or timeout as a string."""
    GlobalHydra.instance().clear()  # a case that raised inside Hydra leaves it initialised
    try:
        with _limited(CASE_LIMIT_S):
            status: int | str = main(args)
    except EpisodeStarted:
        status = "an episode started"
    except CaseTimeout:
        status = f"still running after {CASE_LIMIT_S:g} s"
    finally:
        GlobalHydra.instance().clear()
    return status, capsys.readouterr().err


def _open_handles() -> int:
    """Logging handlers on the root logger plus this process's open file descriptors."""
    fds = Path("/proc/self/fd")
    return len(logging.getLogger().handlers) + (len(list(fds.iterdir())) if fds.is_dir() else 0)


def _assert_no_leak(counts: list[int]) -> None:
    """After the first quarter of the cases, handlers and open files grow no further.

    (Hydra replaces the root logger's handlers on every run that reaches it, and closes
    the log file it opened; a run refused before it leaves them as they were.)
    """
    settled = max(counts[: max(1, len(counts) // 4)])
    assert max(counts) <= settled, f"logging handlers or open files grew: {counts}"


def problems_of(message: str, case: Case, source: str | None) -> list[str]:
    """What is wrong with a bad input's message (empty: nothing)."""
    found = []
    if source is not None and case.names_file and source not in message:
        found.append(f"does not name the file {source}")
    for group in case.culprit:
        if not any(fragment in message for fragment in group):
            found.append(f"names none of {list(group)}")
    if leaked := LEAKED.search(message):
        found.append(f"leaks {leaked.group(0)!r}")
    return found


def _report(failures: list[str], total: int) -> str:
    """The failed cases (the first 40) as one assertion message."""
    shown = "\n".join(failures[:40])
    more = f"\n... and {len(failures) - 40} more" if len(failures) > 40 else ""
    return f"{len(failures)} of {total} cases failed:\n{shown}{more}"


# --- the tests -----------------------------------------------------------------------------


def test_the_cases_are_reproducible_and_many() -> None:
    tasks, overrides = task_cases(), override_cases()
    again = task_cases.__wrapped__(SEED), override_cases.__wrapped__(SEED)  # not the cache
    assert [(c.kind, c.what, c.task) for c in tasks] == [(c.kind, c.what, c.task) for c in again[0]]
    assert [c.overrides for c in overrides] == [c.overrides for c in again[1]]
    assert len(tasks) == TASK_CASES_PER_BASE * len(BASES) and len(overrides) > 70
    kinds = {c.kind for c in tasks}
    assert len(kinds) >= 20, kinds
    assert len({c.task for c in tasks}) > 0.85 * len(tasks)  # few repeats


def test_the_unmutated_bases_load(tmp_path: Path) -> None:
    for base in BASES:
        path = tmp_path / f"{base}.yaml"
        path.write_bytes(_dump(parse_yaml((builtin_task_dir() / f"{base}.yaml").read_text())))
        assert load_task(path).name == base  # the dump round-trips: mutations are the cause


def test_every_malformed_task_file_is_refused_naming_the_entry(tmp_path: Path) -> None:
    failures = []
    cases = [c for c in task_cases() if c.names_file]
    for case in cases:
        path = tmp_path / f"case_{case.index}.yaml"
        assert case.task is not None
        path.write_bytes(case.task)
        try:
            with _limited(CASE_LIMIT_S):  # a hang fails the case; its speed is no oracle
                load_task(path)
        except CaseTimeout:
            failures.append(f"{case.label('task_cases')}: still running after {CASE_LIMIT_S:g} s")
        except TaskFileError as exc:
            message = str(exc)
            found = problems_of(message, case, str(path))
            if len(message) > 2000:
                found.append(f"is {len(message)} characters long")
            if found:
                failures.append(f"{case.label('task_cases')}: {'; '.join(found)}: {message[:300]}")
        except Exception as exc:  # the bug this test looks for
            failures.append(f"{case.label('task_cases')}: raised {type(exc).__name__}: {exc}")
        else:
            failures.append(f"{case.label('task_cases')}: accepted")
    assert not failures, _report(failures, len(cases))


def _cli_sample() -> list[Case]:
    """Task cases for the command line: the world-checked ones, and a stratified sample."""
    cases = task_cases()
    rng = random.Random(SEED + 1)
    chosen = [c for c in cases if not c.names_file]
    by_kind: dict[tuple[str, str], list[Case]] = {}
    for c in cases:
        if c.names_file:
            by_kind.setdefault((c.kind, c.what.split(":", 1)[0]), []).append(c)
    strata = sorted(by_kind)
    rng.shuffle(strata)
    chosen += [rng.choice(by_kind[s]) for s in strata[:CLI_TASK_SAMPLE]]
    return sorted(chosen, key=lambda c: c.index)


def test_goc_run_refuses_malformed_task_files_before_the_first_cycle(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    tripwire: None,
    clean_logging: None,
    scanned_once: None,
) -> None:
    monkeypatch.chdir(tmp_path)
    failures: list[str] = []
    handlers: list[int] = []
    sample = _cli_sample()
    for case in sample:
        path = tmp_path / f"case_{case.index}.yaml"
        assert case.task is not None
        path.write_bytes(case.task)
        args = ["run", "env=kinematic", f"task={path}", f"hydra.run.dir={tmp_path / 'runs'}"]
        status, err = run_cli(args, capsys)
        handlers.append(_open_handles())
        found = [] if status == 2 else [f"exit status {status}"]
        if err.count("error: ") != 1:
            found.append(f"{err.count('error: ')} 'error: ' messages")
        found += problems_of(err, case, str(path))
        if found:
            failures.append(f"{case.label('task_cases')}: {'; '.join(found)}: {err[-400:]}")
    assert not failures, _report(failures, len(sample))
    _assert_no_leak(handlers)


def test_goc_run_refuses_malformed_overrides_before_the_first_cycle(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    tripwire: None,
    clean_logging: None,
    scanned_once: None,
) -> None:
    monkeypatch.chdir(tmp_path)
    failures: list[str] = []
    handlers: list[int] = []
    cases = override_cases()
    for case in cases:
        out = tmp_path / f"case_{case.index}"
        where = f"hydra.sweep.dir={out}" if case.multirun else f"hydra.run.dir={out}"
        env = [] if any(o.startswith("env=") for o in case.overrides) else ["env=kinematic"]
        args = ["run", *(["-m"] if case.multirun else []), *env, *case.overrides]
        status, err = run_cli([*args, where], capsys)
        handlers.append(_open_handles())
        found = [] if status == 2 else [f"exit status {status}"]
        message = err.split("error: ", 1)[-1]
        if err.count("error: ") != 1:
            found.append(f"{err.count('error: ')} 'error: ' messages")
        if case.multirun and "(no job ran)" not in message:
            lines = message.splitlines()[1:]
            if len(lines) < 2 or not all("(bad input; overrides: " in line for line in lines):
                found.append("the sweep does not list each job as bad input")
            found += [p for line in lines for p in problems_of(line, case, None)]
        else:
            found += problems_of(message, case, None)
        if found:
            failures.append(f"{case.label('override_cases')}: {'; '.join(found)}: {err[-400:]}")
    assert not failures, _report(failures, len(cases))
    _assert_no_leak(handlers)


def test_scene_kinds_are_checked_by_the_world(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    tripwire: None,
    clean_logging: None,
    scanned_once: None,
) -> None:
    """A kind no world knows loads (worlds may add kinds: the kinematic ``cloth``) and the
    world refuses it before the first cycle, naming the entry but not the file."""
    monkeypatch.chdir(tmp_path)
    case = next(c for c in task_cases() if not c.names_file)
    path = tmp_path / "kind.yaml"
    assert case.task is not None
    path.write_bytes(case.task)
    load_task(path)
    status, err = run_cli(["run", "env=kinematic", f"task={path}"], capsys)
    assert status == 2 and not problems_of(err, case, None), (case.label("task_cases"), err)


@pytest.mark.parametrize(
    ("overrides", "key", "why"),
    [pytest.param(*gap, marks=pytest.mark.xfail(strict=True, reason=gap[2])) for gap in KNOWN_GAPS],
    ids=[" ".join(gap[0]) for gap in KNOWN_GAPS],
)
def test_known_gaps_are_still_open(
    overrides: tuple[str, ...],
    key: str,
    why: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    tripwire: None,
    clean_logging: None,
    scanned_once: None,
) -> None:
    """Each of :data:`KNOWN_GAPS` breaks the contract (strict xfail: fixing one fails this
    test, so that its values join the generated cases)."""
    monkeypatch.chdir(tmp_path)
    status, err = run_cli(["run", "env=kinematic", *overrides, f"hydra.run.dir={tmp_path}"], capsys)
    message = err.split("error: ", 1)[-1]
    assert status == 2 and key in message and not LEAKED.search(message), (status, err)


def case_counts() -> dict[str, int]:
    """Number of generated cases by kind (task-file and override cases)."""
    counts: dict[str, int] = {}
    for c in [*task_cases(), *override_cases()]:
        counts[c.kind] = counts.get(c.kind, 0) + 1
    return dict(sorted(counts.items()))


def test_case_counts_cover_every_family() -> None:
    counts = case_counts()
    for kind in ("override-value", "unresolved", "unknown-option", "unknown-config-key", "cycle"):
        assert counts.get(kind, 0) > 0, counts
    assert sum(counts.values()) > 390, counts

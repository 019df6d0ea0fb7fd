"""Claims the docs make that no other test checks, each against an oracle of its own.

- docs/plugins.md: a plugin that fails to import is reported by ``goc plugins`` and does not
  break the others (nor a run that uses another plugin).
- docs/perception.md: with ``planner.max_keypoint_age``, a constraint that reads a stale
  keypoint cannot backtrack its edge (a fresh violation does).
- docs/performance.md: the default assignment search stays within 1 % of exhaustive search.
- docs/perception.md, docs/baseline.md: a held keypoint the cameras do not see moves with its
  gripper; an unheld (or released) one stays where it was.
- docs/architecture.md, interfaces/events.py: a ``reassign`` event says how the assignment
  column of the cycle records changed.
"""

from __future__ import annotations

import csv
import itertools
import json
import os
import re
import subprocess
import sys
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from goc_test_helpers import observe

from goc_framework import registry
from goc_framework.cli import CONF_DIR
from goc_framework.cli.hydra_configs import register_plugin_configs
from goc_framework.cli.plugins_report import plugin_table, render
from goc_framework.errors import PluginError
from goc_framework.experiments.metrics import summarize, write_outputs
from goc_framework.interfaces.events import Reassign
from goc_framework.interfaces.planner import CycleRecord
from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import TaskGraph
from goc_framework.model.task_file import load_task
from goc_framework.mpc.cycle import GocMpc
from goc_framework.mpc.options import CycleOptions
from goc_framework.planning.assignment.search import (
    Candidate,
    WaypointContext,
    candidate,
    score,
    solve_candidate,
)

GOC = [sys.executable, "-m", "goc_framework.cli"]

# ------------------------------------------------------------ 1. a plugin that fails to import

BROKEN_MODULE = "goc_broken_plugin"
BROKEN_MESSAGE = "goc-broken needs libbroken, which is not installed"
BROKEN_PLUGIN = f'raise ImportError("{BROKEN_MESSAGE}")\n'


@pytest.fixture(scope="module")
def broken_site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A site directory with an installed distribution whose plugin module raises ImportError.

    The same technique as tests/test_sweeps.py's ``crash`` plugin: a ``*.dist-info`` with an
    ``entry_points.txt`` next to the module it names. The distribution registers one
    perception source (``broken``) and one waypoint solver (``broken_wp``), both in
    groups that hold working plugins too.

    Returns:
        The directory to put on ``sys.path`` (or ``PYTHONPATH``).
    """
    site = tmp_path_factory.mktemp("broken_site")
    info = site / "goc_broken-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: goc-broken\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        f"[goc_framework.perception]\nbroken = {BROKEN_MODULE}:Broken\n\n"
        f"[goc_framework.waypoint_solvers]\nbroken_wp = {BROKEN_MODULE}:BrokenSolver\n"
    )
    (site / f"{BROKEN_MODULE}.py").write_text(BROKEN_PLUGIN)
    return site


def goc(*args: str, cwd: Path, site: Path) -> subprocess.CompletedProcess:
    """``goc ARGS`` in a subprocess that has ``site`` on its ``PYTHONPATH``."""
    env = dict(os.environ, HYDRA_FULL_ERROR="0")
    env["PYTHONPATH"] = os.pathsep.join([str(site), *sys.path])
    return subprocess.run(
        [*GOC, *args], cwd=cwd, capture_output=True, text=True, env=env, timeout=300
    )


def rows_by_name(table: Mapping[str, list[dict[str, Any]]]) -> dict[tuple[str, str], dict]:
    """``(group, name) -> row`` of a :func:`plugin_table`."""
    return {(group, r["name"]): r for group, rows in table.items() for r in rows}


def test_a_broken_plugin_is_reported_and_the_others_still_load(
    broken_site: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """In process: the table without the distribution is the oracle for every other row."""
    before = rows_by_name(plugin_table())
    monkeypatch.syspath_prepend(str(broken_site))
    after = rows_by_name(plugin_table())
    broken = {key: after.pop(key) for key in list(after) if key not in before}
    assert set(broken) == {
        ("goc_framework.perception", "broken"),
        ("goc_framework.waypoint_solvers", "broken_wp"),
    }
    for row in broken.values():
        assert row["distribution"] == "goc-broken" and row["version"] == "0.1"
        assert row["loads"] is False
        assert row["error"] == f"ImportError: {BROKEN_MESSAGE}"
    assert after == before  # every other plugin reads exactly as without the broken one
    line = rf"^ +broken +goc-broken 0\.1 +FAILS: ImportError: {re.escape(BROKEN_MESSAGE)}$"
    assert re.search(line, render(plugin_table()), re.MULTILINE)
    # the registry: the broken plugin is a PluginError naming it; its neighbours load
    with pytest.raises(PluginError, match=rf"perception plugin 'broken' .* {BROKEN_MESSAGE}"):
        registry.load("perception", "broken")
    assert registry.create("perception", "ground_truth").name == "ground_truth"
    assert type(registry.create("waypoint", "sqp")) is registry.load("waypoint", "sqp")
    # Hydra's config groups: the broken ones are skipped and named, the others stored
    broken_configs = register_plugin_configs([CONF_DIR])
    assert sorted(broken_configs) == ["perception/broken", "waypoint/broken_wp"]


ATTR_MODULE = "goc_attr_broken_plugin"
ATTR_MESSAGE = "module 'libfoo' has no attribute 'Bar'"


@pytest.fixture(scope="module")
def attr_site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Like ``broken_site``, but the plugin module raises AttributeError, not ImportError.

    (An API a plugin needs that its dependency dropped: ``libfoo.Bar`` no longer exists.)
    """
    site = tmp_path_factory.mktemp("attr_site")
    info = site / "goc_attr_broken-0.2.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: goc-attr-broken\nVersion: 0.2\n")
    (info / "entry_points.txt").write_text(
        f"[goc_framework.horizon_solvers]\nattr_broken = {ATTR_MODULE}:Solver\n"
    )
    (site / f"{ATTR_MODULE}.py").write_text(f'raise AttributeError("{ATTR_MESSAGE}")\n')
    return site


def test_a_plugin_raising_attribute_error_on_import_is_reported_not_fatal(
    attr_site: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Any exception of a plugin's import is a failing row, with its type and message."""
    before = rows_by_name(plugin_table())
    monkeypatch.syspath_prepend(str(attr_site))
    after = rows_by_name(plugin_table())
    row = after.pop(("goc_framework.horizon_solvers", "attr_broken"))
    assert row == {
        "name": "attr_broken",
        "distribution": "goc-attr-broken",
        "version": "0.2",
        "loads": False,
        "error": f"AttributeError: {ATTR_MESSAGE}",
    }
    assert after == before
    line = (
        rf"^ +attr_broken +goc-attr-broken 0\.2 +FAILS: AttributeError: {re.escape(ATTR_MESSAGE)}$"
    )
    assert re.search(line, render(plugin_table()), re.MULTILINE)


def test_goc_plugins_and_goc_run_survive_a_broken_plugin(broken_site: Path, tmp_path: Path) -> None:
    """Through the command line, as a user with a broken plugin installed sees it."""
    res = goc("plugins", "--json", cwd=tmp_path, site=broken_site)
    assert res.returncode == 0, res.stderr
    table = json.loads(res.stdout)
    (row,) = [r for r in table["goc_framework.perception"] if r["name"] == "broken"]
    assert not row["loads"] and BROKEN_MESSAGE in row["error"]
    others = [r for rows in table.values() for r in rows if r["distribution"] != "goc-broken"]
    assert others and all(r["loads"] for r in others), [r for r in others if not r["loads"]]
    text = goc("plugins", cwd=tmp_path, site=broken_site)
    assert text.returncode == 0 and f"FAILS: ImportError: {BROKEN_MESSAGE}" in text.stdout
    # a run with another plugin of the same groups works
    out = tmp_path / "run"
    args = ("run", "perception=ground_truth", "solver/waypoint=sqp", "max_time=0.2")
    res = goc(*args, f"hydra.run.dir={out}", cwd=tmp_path, site=broken_site)
    assert res.returncode == 0, res.stderr
    warning = f"perception plugin 'broken' ({BROKEN_MODULE}:Broken) fails to load: {BROKEN_MESSAGE}"
    # a run imports only the plugins it uses (the configs are registered lazily): the broken
    # one is not even imported, so it neither stops nor slows the run
    assert warning not in res.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["cycles"] > 0
    # selecting the broken one is bad input: exit 2 without a traceback, the reason reported
    res = goc("run", "perception=broken", "max_time=0.2", cwd=tmp_path, site=broken_site)
    assert res.returncode == 2 and warning in res.stderr, res.stderr
    assert "Traceback" not in res.stderr


# ------------------------------------------------- hand-made pick-and-place for the cycle tests

PICK_PLACE: dict[str, Any] = {
    "name": "claims_pick_place",
    "agents": [{"name": "a"}, {"name": "b"}],
    "keypoints": {"box": {"object": "box"}, "goal": {"position": [0.3, 0.0, 0.02]}},
    "subtasks": ["move"],
    "nodes": [
        {"id": "grasp", "subtask": "move", "constraints": [{"type": "grasp", "keypoint": "box"}]},
        {
            "id": "place",
            "subtask": "move",
            "constraints": [
                {"type": "at", "keypoint": "box", "target": "goal", "tol": 0.01},
                {"type": "release", "keypoint": "box"},
            ],
        },
    ],
    "edges": [
        {"from": "grasp", "to": "place", "constraints": [{"type": "hold", "keypoint": "box"}]}
    ],
}
"""One subtask (``move``: grasp the box, place it on the goal) that either agent can do."""
BOX = np.array([0.0, 0.0, 0.02])
NEAR_BOX = [0.0, -0.05, 0.02, 0.0]
PARKED = [0.3, 0.5, 0.2, 0.0]
"""Agent b, out of the way."""
DT = 0.05


def pick_place() -> TaskGraph:
    """The task graph of :data:`PICK_PLACE`."""
    return load_task(PICK_PLACE)


def waypoint(mpc: GocMpc, agent: int, node: str) -> np.ndarray:
    """The planned waypoint ``(x, y, z, theta)`` of ``agent`` at ``node``."""
    assert mpc.cand is not None and mpc.cand.solution is not None
    return np.asarray(mpc.cand.problem.waypoint(mpc.cand.solution.w, agent, node), float)


def grasped(solvers: tuple, **options: Any) -> tuple[GocMpc, np.ndarray, float]:
    """A controller whose agent a has just grasped the box.

    Returns:
        The controller, agent a's configuration at the grasp, and the world time [s].
    """
    mpc = GocMpc(pick_place(), *solvers, options=CycleOptions(**options))
    first = observe([NEAR_BOX, PARKED], {"box": BOX})
    mpc.reset(first)
    mpc.step(first)
    assert mpc.assign == (0,), "agent a, next to the box, does the subtask"
    q_grasp = waypoint(mpc, 0, "grasp")
    out = mpc.step(observe([q_grasp, PARKED], {"box": BOX}, t=DT, closed=[True, False]))
    assert [e.node for e in out.record.events] == ["grasp"]
    return mpc, q_grasp, DT


def backtracks(out: Any) -> list[tuple[str, str]]:
    """``(node, edge)`` of every backtrack event of a cycle output."""
    return [(e.node, e.edge) for e in out.record.events if e.type == "backtrack"]


# ---------------------------------------------------- 2. a stale keypoint cannot backtrack


@pytest.mark.parametrize(
    ("max_age", "age", "backtracks_now"),
    [
        (0.2, 1.0, False),  # stale: older than the limit, its violation is not evidence
        (0.2, 0.0, True),  # fresh: the same violation backtracks
        (float("inf"), 1.0, True),  # the default: no keypoint is ever too old
    ],
)
def test_a_stale_keypoint_cannot_backtrack_its_edge(
    solvers: tuple, max_age: float, age: float, backtracks_now: bool
) -> None:
    mpc, q_grasp, t = grasped(solvers, max_keypoint_age=max_age)
    tol = next(c.tol for e in mpc.task.edges for c in e.constraints if c.type_name == "hold")
    knocked = BOX + np.array([0.0, 4 * tol, 0.0])  # far outside the hold edge's tolerance
    obs = observe([q_grasp, PARKED], {"box": knocked}, t=t + DT, closed=[True, False])
    obs.keypoint_age = {"box": age}
    out = mpc.step(obs)
    if backtracks_now:
        assert backtracks(out) == [("grasp", "grasp->place")]
        assert mpc.remaining == {"grasp", "place"}
    else:
        assert backtracks(out) == [] and mpc.remaining == {"place"}
        # the same (still violating) estimate, now fresh: it backtracks
        again = observe([q_grasp, PARKED], {"box": knocked}, t=t + 2 * DT, closed=[True, False])
        out = mpc.step(again)
        assert backtracks(out) == [("grasp", "grasp->place")]
        assert mpc.remaining == {"grasp", "place"}


# ---------------------------------------- 4. unseen held keypoints move with their gripper


def test_an_unseen_held_keypoint_moves_with_its_gripper(solvers: tuple) -> None:
    mpc, q_grasp, seen_at = grasped(solvers)
    offset = BOX - q_grasp[:3]  # r_k = p_k - q_holder, when the grasp completed
    q, t = q_grasp.copy(), seen_at
    for step in ([0.05, 0.0, 0.08], [0.1, 0.02, 0.05], [0.12, -0.03, 0.0]):
        q[:3] += step
        t += DT
        out = mpc.step(observe([q, PARKED], {}, t=t, closed=[True, False]))  # box not seen
        np.testing.assert_allclose(mpc.memory.known["box"], q[:3] + offset, atol=1e-12)
        np.testing.assert_allclose(mpc.memory.known["box"] - BOX, q[:3] - q_grasp[:3], atol=1e-12)
        assert backtracks(out) == []  # the carried estimate satisfies the hold edge
        assert "grasp" not in mpc.remaining
    # its age goes on growing while it is carried unseen
    completed = mpc.memory.complete(observe([q, PARKED], {}, t=t + DT, closed=[True, False]))
    assert completed.keypoint_age["box"] == pytest.approx(t + DT - seen_at)


def test_an_unseen_unheld_keypoint_stays_put(solvers: tuple) -> None:
    mpc = GocMpc(pick_place(), *solvers)
    first = observe([[0.0, -0.3, 0.2, 0.0], PARKED], {"box": BOX})
    mpc.reset(first)
    mpc.step(first)
    q = np.array([0.0, -0.3, 0.2, 0.0])
    for i in range(1, 4):
        q[:3] += [0.03, 0.05, -0.03]  # agent a moves (towards the box); nothing is held
        mpc.step(observe([q, PARKED], {}, t=i * DT))
        np.testing.assert_array_equal(mpc.memory.known["box"], BOX)
        assert mpc.remaining == {"grasp", "place"}


def test_a_released_keypoint_stays_where_it_was_put(solvers: tuple) -> None:
    mpc, q_grasp, t = grasped(solvers)
    offset = BOX - q_grasp[:3]
    t += DT
    mpc.step(observe([q_grasp, PARKED], {}, t=t, closed=[True, False]))
    q_place = waypoint(mpc, 0, "place")
    put = q_place[:3] + offset
    t += DT
    out = mpc.step(observe([q_place, PARKED], {"box": put}, t=t, closed=[True, False]))
    assert [e.node for e in out.record.events] == ["place"] and not mpc.remaining
    np.testing.assert_array_equal(mpc.memory.known["box"], put)
    q = q_place.copy()
    for _ in range(3):  # the gripper leaves; the box is hidden (and no longer held)
        q[:3] += [0.0, -0.04, 0.06]
        t += DT
        mpc.step(observe([q, PARKED], {}, t=t))  # done: the cycle still reads the memory
        np.testing.assert_array_equal(mpc.memory.known["box"], put)


# ------------------------------------------------------------------- 5. reassign events


def reassign_observations() -> Iterator[Observation]:
    """Nine frames in which the box is next to agent a, then b, then a again, ...

    The box does not move and nothing is grasped (each agent stays 6 cm short of it), so the
    subtask has no progress and stays free for the search.
    """
    near_a, near_b = [0.0, -0.06, 0.02, 0.0], [0.0, 0.06, 0.02, 0.0]
    far_a, far_b = [0.0, -0.6, 0.3, 0.0], [0.0, 0.6, 0.3, 0.0]
    for i, (qa, qb) in enumerate(
        [(near_a, far_b)] * 3 + [(far_a, near_b)] * 3 + [(near_a, far_b)] * 3
    ):
        yield observe([qa, qb], {"box": BOX}, t=i * DT)


def test_reassign_events_match_the_assignment_column(solvers: tuple, tmp_path: Path) -> None:
    # the search in the cycles: a worker's reply would come when its process is up
    options = CycleOptions(reassign_period=1, search_workers=0)
    mpc = GocMpc(pick_place(), *solvers, options=options)
    obs = list(reassign_observations())
    mpc.reset(obs[0])
    records: list[CycleRecord] = [mpc.step(o).record for o in obs]
    assert all("grasp" in r.remaining for r in records), "nothing progresses in this scenario"
    # the oracle: the assignment column of consecutive records
    changes = [
        (i, list(prev.assign), list(cur.assign))
        for i, (prev, cur) in enumerate(itertools.pairwise(records), 1)
        if prev.assign != cur.assign
    ]
    assert [c[2] for c in changes] == [[1], [0]], "the nearer agent takes the subtask"
    events = [(i, e) for i, r in enumerate(records) for e in r.events if e.type == "reassign"]
    assert [(i, e.from_, e.to) for i, e in events] == changes
    for i, e in events:
        assert isinstance(e, Reassign) and e.t == records[i].t
        assert e.as_dict() == {"type": "reassign", "from": e.from_, "to": e.to, "t": e.t}
    # the same in the files of a run: cycles.csv's assignment column and events.json
    all_events = [e for r in records for e in r.events]
    write_outputs(tmp_path, summarize(records, all_events), records, all_events)
    with (tmp_path / "cycles.csv").open() as f:
        rows = list(csv.DictReader(f))
    column = [[int(a) for a in row["assignment"].split()] for row in rows]
    file_changes = [
        (i, prev, cur) for i, (prev, cur) in enumerate(itertools.pairwise(column), 1) if prev != cur
    ]
    recorded = json.loads((tmp_path / "events.json").read_text())
    reassigns = [e for e in recorded if e["type"] == "reassign"]
    assert [(e["from"], e["to"]) for e in reassigns] == [(p, c) for _, p, c in file_changes]
    csv_times = [float(rows[i]["t"]) for i, _, _ in file_changes]  # rounded to 1 us
    assert [e["t"] for e in reassigns] == pytest.approx(csv_times, abs=1e-6)
    for i, _, _ in file_changes:
        assert "reassign" in rows[i]["events"]
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["reassignments"] == len(file_changes)


# -------------------------------------------- 3. the model search within 1 % of exhaustive

GAP_TOLERANCE = 0.01
"""docs/performance.md: every search of the measured runs is within 1 % of exhaustive."""
GAP_RUNS = [("multi_stacking_5x2", seed) for seed in range(3)] + [
    ("multi_stacking_5x3", seed) for seed in range(2)
]
"""Small enough that every search can be checked against every assignment's NLP."""


def free_subtasks(ctx: WaypointContext) -> list[int]:
    """Subtasks none of whose nodes is complete: the ones the search may move (docs)."""
    remaining = set(ctx.remaining)
    return [
        k
        for k in range(len(ctx.task.subtasks))
        if all(v in remaining for v, n in ctx.task.nodes.items() if k in ctx.task.subtasks_of(n))
    ]


def exhaustive_best(
    ctx: WaypointContext,
    solver: Any,
    incumbent: Sequence[int],
    warm: Mapping[tuple[int, str], np.ndarray],
    balance: float,
) -> float:
    """The best score over every assignment of the free subtasks (the oracle).

    Every assignment is enumerated here, its waypoint NLP built and solved with the
    planner's own pieces, and scored as the search scores (``sum L_j + balance max L_j``).
    """
    free = free_subtasks(ctx)
    best = float("inf")
    for combo in itertools.product(range(ctx.task.num_agents), repeat=len(free)):
        assign = list(incumbent)
        for k, j in zip(free, combo, strict=True):
            assign[k] = j
        cand = candidate(ctx, assign)
        if cand is not None:
            best = min(best, score(solve_candidate(cand, solver, warm), balance))
    return best


@pytest.mark.slow
@pytest.mark.parametrize(("task_name", "seed"), GAP_RUNS, ids=[f"{n}-{s}" for n, s in GAP_RUNS])
def test_the_model_search_is_within_one_percent_of_exhaustive(task_name: str, seed: int) -> None:
    """Every search of a kinematic episode, against exhaustive search on the same cycle."""
    task = load_task(task_name)
    world = registry.create("env", "kinematic")
    perception = registry.create("perception", "ground_truth")
    perception.reset(task)
    mpc = GocMpc(
        task,
        registry.create("waypoint", "sqp"),  # the run's defaults (goc run, goc bench)
        registry.create("timing", "varpro"),
        registry.create("horizon", "piqp"),
        CycleOptions(search_workers=0),  # the searches in this process, where the hook sees them
    )
    assert mpc.search_options.strategy == "model"
    ratios: list[float] = []

    def measure(
        ctx: WaypointContext,
        incumbent: tuple[int, ...],
        warm: dict[tuple[int, str], np.ndarray],
        chosen: Candidate | None,
    ) -> None:
        best = exhaustive_best(ctx, mpc.waypoint_solver, incumbent, warm, mpc.opts.balance)
        assert np.isfinite(best), "every search of these runs has a feasible assignment"
        ratios.append(float("inf") if chosen is None else score(chosen, mpc.opts.balance) / best)

    mpc.on_search = measure
    obs = perception.observe(world.reset(task, seed))
    mpc.reset(obs)
    event_cycles = 0
    for _ in range(400):
        out = mpc.step(obs)
        event_cycles += bool(out.record.events)
        if mpc.done:
            break
        obs = perception.observe(world.step(out.command))
    # a search at the start and after every event but the last (which ends the episode)
    assert event_cycles > 1 and len(ratios) >= event_cycles
    worst = max(ratios)
    assert worst <= 1 + GAP_TOLERANCE, f"searches {len(ratios)}, worst {worst:.4f}x exhaustive"

"""The kinematic world's cloth: a mass-spring grid (rest, drop, grasp, fold) and its keypoints."""

from __future__ import annotations

from typing import Any

import goc_kinematic.cloth as cloth_module
import numpy as np
import pytest
from goc_kinematic.cloth import Cloth, parse_cloth, place_cloth
from goc_kinematic.world import KinematicWorld

from goc_framework.errors import ConfigError, TaskFileError
from goc_framework.interfaces.world import Command
from goc_framework.model.graph import Agent, KeypointSpec, TaskGraph
from goc_framework.model.task_file import load_task, parse_task

DT, SUB, SWEEPS = 0.05, 2, 4
THICK = 0.002


def cloth(res: int = 9, **extra):
    spec = parse_cloth(
        "cloth", {"kind": "cloth", "size": 0.3, "resolution": res, "position": [0, 0], **extra}
    )
    return place_cloth(spec, np.random.default_rng(0), 0.0)


def structural(c) -> np.ndarray:
    n = c.spec.resolution[0]
    return c.stretch()[: 2 * n * (n - 1)]


def test_rest_lengths_hold_and_a_cloth_at_rest_stays_flat() -> None:
    c = cloth()
    c.asleep = False
    q = np.zeros((0, 3))
    for _ in range(20):
        c.step(DT, q, q, SUB, SWEEPS)
    assert np.allclose(c.stretch(), 1.0, atol=1e-6)
    assert np.allclose(c.x[:, 2], THICK)
    assert c.at_rest()


def test_a_dropped_cloth_lies_flat_on_the_table() -> None:
    c = cloth()
    c.x[:, 2] += 0.10
    c.asleep = False
    spent = c.relax(DT, SUB, SWEEPS, max_time=5.0)
    assert spent < 5.0 and c.asleep
    assert np.allclose(c.x[:, 2], THICK, atol=1e-4)
    assert np.abs(structural(c) - 1.0).max() < 0.01
    assert np.allclose(c.centre[:2], 0.0, atol=1e-3)


def test_a_grasped_corner_follows_the_gripper_and_falls_when_released() -> None:
    c = cloth()
    i = c.corner(1, -1)
    q0 = c.x[i][None].copy()
    assert c.pinch(0, q0[0]) == [i]
    path = [
        q0[0] + np.array([-0.15 * s / 40, 0.0, 0.12 * np.sin(np.pi * s / 80)]) for s in range(1, 41)
    ]
    q = q0
    for target in path:
        c.step(DT, q, target[None], SUB, SWEEPS)
        q = target[None]
        assert np.allclose(c.x[i], q[0])  # pinned exactly to the gripper
    assert c.x[:, 2].max() > 0.1  # the cloth hangs from the lifted corner
    assert np.percentile(structural(c), 95) < 1.15  # and does not stretch much
    c.release(0)
    c.relax(DT, SUB, SWEEPS, max_time=5.0)
    assert c.x[i, 2] < 0.01  # fell back onto the table (or the cloth under it)
    assert not c.pins


def test_pinching_a_folded_corner_takes_every_layer() -> None:
    c = cloth()
    top, bottom = c.corner(1, -1), c.corner(-1, -1)
    c.x[top] = c.x[bottom] + np.array([0.008, 0.004, 2 * THICK])
    picked = c.pinch(1, c.x[top])
    assert set(picked) == {top, bottom}


@pytest.mark.parametrize(("substeps", "sweeps"), [(SUB, SWEEPS), (3, 1)])
def test_a_cloth_step_costs_its_sweeps_while_awake_and_nothing_asleep(
    monkeypatch: pytest.MonkeyPatch, substeps: int, sweeps: int
) -> None:
    # the work of a step is fixed: ``substeps`` substeps of ``sweeps`` projection sweeps
    # while the cloth is awake, however it moves; none at all while it sleeps (how fast a
    # sweep is belongs in `goc bench`, not here)
    calls = {"substep": 0, "sweep": 0}
    project, substep = cloth_module._project, Cloth._substep

    def counted_project(*args: Any) -> None:
        calls["sweep"] += 1
        project(*args)

    def counted_substep(self: Cloth, *args: Any) -> None:
        calls["substep"] += 1
        substep(self, *args)

    monkeypatch.setattr(cloth_module, "_project", counted_project)
    monkeypatch.setattr(Cloth, "_substep", counted_substep)

    def step(c: Cloth, q0: np.ndarray, q1: np.ndarray) -> tuple[int, int]:
        before = dict(calls)
        c.step(DT, q0, q1, substeps, sweeps)
        return calls["substep"] - before["substep"], calls["sweep"] - before["sweep"]

    c = cloth()
    assert c.asleep  # laid out flat at rest
    x = c.x.copy()
    none = np.zeros((0, 3))
    assert step(c, none, none) == (0, 0)
    np.testing.assert_array_equal(c.x, x)
    i = c.corner(1, 1)
    q = c.x[i][None].copy()
    c.pinch(0, q[0])
    for _ in range(20):  # dragged by a corner: awake, every step the same work
        nxt = q + np.array([[-0.005, 0.0, 0.004]])
        assert step(c, q, nxt) == (substeps, substeps * sweeps)
        q = nxt
        np.testing.assert_allclose(c.x[i], q[0])
        assert not c.asleep
    c.release(0)
    c.relax(DT, substeps, sweeps, max_time=5.0)
    assert c.asleep
    x = c.x.copy()
    assert step(c, none, none) == (0, 0)  # asleep again: free
    np.testing.assert_array_equal(c.x, x)


@pytest.mark.parametrize(
    ("entry", "match"),
    [
        ({"kind": "cloth", "position": [0, 0], "colour": 1}, "unknown key.*valid for a cloth"),
        (
            {"kind": "cloth", "position": [0, 0], "resolution": 2},
            "resolution must be an integer >= 3",
        ),
        ({"kind": "cloth"}, "missing 'position'"),
        (
            {"kind": "cloth", "position": [0, 0], "friction": 2},
            r"friction must be a number in \[0, 1\]",
        ),
    ],
)
def test_bad_cloth_entries_raise(entry, match) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_cloth("cloth", entry)


def cloth_task(keypoints: dict[str, KeypointSpec], objects=None) -> TaskGraph:
    objects = objects or {"cloth": {"kind": "cloth", "size": 0.3, "position": [0.0, 0.0]}}
    agents = (
        Agent("left", base=np.array([0.0, -0.6, 0.0])),
        Agent("right", base=np.array([0.0, 0.6, 0.0])),
    )
    return TaskGraph("t", agents, keypoints, (), {}, (), scene={"objects": objects})


def test_world_reports_cloth_corners_and_a_closing_gripper_carries_one() -> None:
    task = cloth_task(
        {
            "c": KeypointSpec("c", object="cloth", corner=(1, -1)),
            "centre": KeypointSpec("centre", object="cloth"),
        }
    )
    world = KinematicWorld()
    obs = world.reset(task, 0)
    assert np.allclose(obs.keypoints["c"], [0.15, -0.15, THICK])
    assert np.allclose(obs.keypoints["centre"], [0.0, 0.0, THICK])
    assert obs.frames == {}  # cameras are off by default

    def cmd(q, close):
        return Command(DT, q[None], np.zeros((1, 2, 4)), np.array(close))

    q = obs.q.copy()
    q[0, :3] = obs.keypoints["c"]
    for _ in range(60):
        obs = world.step(cmd(q, [False, False]))
    obs = world.step(cmd(q, [True, False]))
    lifted = q.copy()
    lifted[0, 2] = 0.1
    for _ in range(20):
        obs = world.step(cmd(lifted, [True, False]))
    assert np.allclose(obs.keypoints["c"], obs.q[0, :3], atol=1e-9)
    assert world.evaluate().reason == "object cloth is held by agent left"
    for _ in range(5):
        obs = world.step(cmd(lifted, [False, False]))
    world.settle()
    assert world.evaluate().success
    assert world._keypoints()["c"][2] < 0.01


def test_corner_keypoints_need_a_cloth() -> None:
    task = cloth_task(
        {"c": KeypointSpec("c", object="box", corner=(1, 1))},
        objects={"box": {"kind": "cube", "size": 0.04, "position": [0.1, 0.0]}},
    )
    with pytest.raises(ConfigError, match=r"a `corner` needs a cloth object.*cloths in the scene"):
        KinematicWorld().reset(task, 0)


TASK = {
    "name": "t",
    "agents": [{"name": "a"}],
    "keypoints": {"c": {"object": "cloth", "corner": [1, -1]}},
    "nodes": [{"id": "n", "agent": "a", "constraints": [{"type": "grasp", "keypoint": "c"}]}],
}


@pytest.mark.parametrize(
    ("corner", "match"),
    [
        ([1, 0], r"valid: \[-1, -1\], \[-1, 1\], \[1, -1\], \[1, 1\]"),
        ([1], "cloth corner"),
        ("xy", "cloth corner"),
    ],
)
def test_task_file_validates_corners(corner, match) -> None:
    data = {**TASK, "keypoints": {"c": {"object": "cloth", "corner": corner}}}
    with pytest.raises(TaskFileError, match=match):
        parse_task(data)


def test_task_file_corner_needs_an_object_and_parses() -> None:
    with pytest.raises(TaskFileError, match="needs the cloth's `object"):
        parse_task({**TASK, "keypoints": {"c": {"position": [0, 0, 0], "corner": [1, 1]}}})
    task = parse_task(TASK)
    assert task.keypoints["c"].corner == (1, -1) and task.keypoints["c"].object == "cloth"


def test_cloth_folding_task_loads_with_two_synchronised_folds() -> None:
    task = load_task("cloth_folding")
    assert {v for v, n in task.nodes.items() if len(n.actors) == 2} == {"fold1", "fold2"}
    assert {k for k, s in task.keypoints.items() if s.corner} == {
        "far_left",
        "far_right",
        "near_left",
        "near_right",
    }


def test_sync_record_measures_when_each_agent_arrived() -> None:
    from goc_kinematic.sync import SyncRecord

    task = load_task("cloth_folding")
    rec = SyncRecord(task)
    q = np.zeros((2, 3))
    for k in range(10):  # agent 0 is there from t = 0.1 on; agent 1 arrives at t = 0.4
        t = 0.05 * k
        q = np.array([[0.0 if t >= 0.1 else 0.1, 0.0, 0.0], [0.0 if t >= 0.4 else 0.1, 0.0, 0.0]])
        rec.visit(t, q)
    rec.released(0.45, {0: {"far_left"}, 1: {"far_right"}})
    gaps = rec.gaps(task)
    assert set(gaps) == {"fold1"}
    assert gaps["fold1"] == pytest.approx(0.3, abs=0.05)

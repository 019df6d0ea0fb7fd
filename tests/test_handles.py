"""Object-frame keypoint offsets (a cup's handle), tolerances on bound constraints, hold chains
through shared nodes, and agents that hold still (wait points, zero-length segments)."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
from goc_kinematic.world import KinematicWorld

from goc_framework import TaskFileError, load_task
from goc_framework.errors import ConfigError
from goc_framework.interfaces.world import Command
from goc_framework.model.constraints import Height, Tilt
from goc_framework.model.scene import parse_object
from goc_framework.model.task_file import parse_task
from goc_framework.planning.agent_rows import still as _still
from goc_framework.planning.problems.waypoint import tightened
from goc_framework.planning.traversal import hold_intervals

CUP = {"kind": "cup", "size": [0.12, 0.12, 0.08], "position": [0.0, 0.0]}


def test_handle_box_sticks_out_of_the_named_wall_flush_with_the_rim() -> None:
    spec = parse_object("c", {**CUP, "handle": {"size": [0.1, 0.02, 0.03], "side": "-x"}})
    centre, half = spec.handle_box()
    np.testing.assert_allclose(centre, [-(0.06 + 0.05), 0.0, 0.04 - 0.015])
    np.testing.assert_allclose(half, [0.05, 0.01, 0.015])
    assert parse_object("d", CUP).handle_box() is None


@pytest.mark.parametrize(
    ("entry", "fragment"),
    [
        ({**CUP, "kind": "cube", "handle": {"size": [0.1, 0.02, 0.03]}}, "only a cup"),
        ({**CUP, "handle": {"size": [0.1, 0.02, 0.03], "side": "up"}}, "valid: +x, +y, -x, -y"),
        ({**CUP, "handle": {"size": [0.1, 0.0, 0.03]}}, "must be positive"),
        ({**CUP, "handle": {"length": 0.1}}, "{size: [length, width, height], side}"),
        ({**CUP, "handle": {"size": [0.1, 0.02, 0.03], "colour": "red"}}, "unknown key(s)"),
    ],
)
def test_bad_handles_are_named(entry, fragment) -> None:
    with pytest.raises(ConfigError) as err:
        parse_object("c", entry)
    assert fragment in str(err.value) and "scene.objects.c.handle" in str(err.value)


TASK = {
    "name": "t",
    "agents": [{"name": "a"}],
    "keypoints": {"h": {"object": "cup", "offset": [0.0, 0.1, 0.02]}},
    "nodes": [{"id": "n", "agent": "a", "constraints": [{"type": "grasp", "keypoint": "h"}]}],
}


def test_offset_keypoints_parse_and_bad_ones_are_named() -> None:
    spec = parse_task(TASK).keypoints["h"]
    assert spec.object == "cup" and np.allclose(spec.offset, [0.0, 0.1, 0.02])
    bad = copy.deepcopy(TASK)
    bad["keypoints"]["h"] = {"position": [0, 0, 0], "offset": [0, 0, 0]}
    with pytest.raises(TaskFileError, match="needs the body's `object"):
        parse_task(bad)
    bad["keypoints"]["h"] = {"object": "cup", "offset": [0, 0, 0], "corner": [1, 1]}
    with pytest.raises(TaskFileError, match="both `corner` and `offset`"):
        parse_task(bad)
    bad["keypoints"]["h"] = {"object": "cup", "offset": [0, 0]}
    with pytest.raises(TaskFileError, match="offset"):
        parse_task(bad)


def _move(world: KinematicWorld, obs, j: int, target, closed, steps: int = 80):
    for _ in range(steps):
        q = np.asarray(obs.q, float).copy()
        q[j, :3] = target
        obs = world.step(Command(world.control_dt, q[None], np.zeros((1, *q.shape)), closed))
    return obs


def test_kinematic_handle_keypoint_follows_its_body_and_is_a_grasp_point() -> None:
    task = load_task("pick_and_pour")
    world = KinematicWorld(grasp_radius=0.02)
    obs = world.reset(task, 0)
    r = np.asarray(task.keypoints["handle"].offset)
    np.testing.assert_allclose(obs.keypoints["handle"] - obs.keypoints["container"], r)
    open_ = np.array([False, False])
    handle = obs.keypoints["handle"]
    obs = _move(world, obs, 1, handle + np.array([0.0, 0.0, 0.05]), open_)
    obs = _move(world, obs, 1, handle, open_)
    closed = np.array([False, True])
    obs = _move(world, obs, 1, handle, closed, steps=2)
    assert world.held_by["container"] == 1  # taken by its handle, 13 cm from its centre
    obs = _move(world, obs, 1, handle + np.array([-0.1, 0.05, 0.1]), closed)
    np.testing.assert_allclose(
        obs.keypoints["handle"], handle + np.array([-0.1, 0.05, 0.1]), atol=1e-6
    )
    np.testing.assert_allclose(obs.keypoints["handle"] - obs.keypoints["container"], r)


def test_offset_on_a_cloth_is_refused() -> None:
    data = {
        **TASK,
        "scene": {"objects": {"cup": {"kind": "cloth", "size": [0.2, 0.2], "position": [0, 0]}}},
        "keypoints": {"h": {"object": "cup", "offset": [0.0, 0.1, 0.0]}},
    }
    with pytest.raises(ConfigError, match="needs a rigid body"):
        KinematicWorld().reset(parse_task(data), 0)


@pytest.mark.parametrize(
    ("c", "theta_or_z", "expected"),
    [
        (Tilt("cup", min=2.0, tol=0.2), 1.85, [-0.05]),  # within the slack
        (Tilt("cup", min=2.0, tol=0.2), 1.7, [0.1]),
        (Tilt("cup", min=-0.05, max=0.05, tol=0.1), 0.12, [-0.27, -0.03]),
        (Height("cup", min=0.2, tol=0.02), 0.19, [-0.01]),
    ],
)
def test_bound_constraints_allow_their_tolerance(c, theta_or_z, expected) -> None:
    z = np.zeros(4)
    z[3 if isinstance(c, Tilt) else 2] = theta_or_z
    np.testing.assert_allclose(c.value(z[: c.size]), expected, atol=1e-12)
    # the Jacobian does not depend on tol: finite differences
    eps = 1e-6
    fd = np.stack(
        [(c.value(z[: c.size] + eps * e) - c.value(z[: c.size])) / eps for e in np.eye(c.size)],
        axis=1,
    )
    np.testing.assert_allclose(c.jacobian(z[: c.size]), fd, atol=1e-6)


def test_planning_tightens_bound_tolerances_too() -> None:
    task = load_task("pick_and_pour")
    plan = tightened(task, 0.2)
    tilt = next(c for c in plan.nodes["pour"].constraints if isinstance(c, Tilt))
    assert tilt.tol == pytest.approx(0.04) and tilt.min == 2.1  # plans for >= 2.06 rad


def test_hold_chains_follow_each_carrier_through_a_shared_node() -> None:
    task = load_task("pick_and_pour")
    actors = {v: task.actors_of(task.nodes[v], (0, 1)) for v in task.nodes}
    spans = {(iv.agent, iv.first, iv.last) for iv in hold_intervals(task, task.order, actors)}
    # `meet` passes the cup on to `pour` (agent 0) and the container to `wait` (agent 1)
    assert spans == {(0, "grasp_cup", "put_cup"), (1, "grasp_container", "put_container")}


def test_still_compares_position_and_tilt() -> None:
    a = np.array([0.1, 0.2, 0.3, 0.0])
    assert _still(a, a + np.array([0.005, 0.0, 0.0, 0.02]))
    assert not _still(a, a + np.array([0.02, 0.0, 0.0, 0.0]))
    assert not _still(a, a + np.array([0.0, 0.0, 0.0, 2.0]))  # turning where it stands is a motion


def test_a_waiting_agent_is_held_where_it_began_to_wait() -> None:
    """After `meet` the container holder waits (inside the pourer's clearance ball) for
    `upright`: pushed 1 cm off, it is commanded back, not left wherever it drifted."""
    from goc_framework import registry
    from goc_framework.mpc.planner import GocMpcPlanner

    planner = GocMpcPlanner(
        registry.create("waypoint", "sqp"),
        registry.create("timing", "varpro"),
        registry.create("horizon", "piqp"),
        clearance=0.25,  # ManiSkill's: the holder at the handle is well inside it
    )
    task = load_task("pick_and_pour")
    world = KinematicWorld()
    obs = world.reset(task, 0)
    planner.reset(task, obs)
    for _ in range(400):
        out = planner.step(obs)
        if any(e.get("node") == "meet" for e in out.record.events):
            break
        obs = world.step(out.command)
    else:
        pytest.fail("the agents never met")
    obs = world.step(out.command)
    out = planner.step(obs)
    mpc = planner.mpc
    assert 1 in mpc.waiting, "the holder waits for the pourer's `upright`"
    held = mpc.waiting[1][1].copy()
    q, qd = np.asarray(obs.q, float).copy(), np.asarray(obs.qd, float).copy()
    q[1, 1] += 0.01
    qd[1, 1] = 0.05  # and still drifting away (an arm sagging under its load)
    pushed = type(obs)(**{**obs.__dict__, "q": q, "qd": qd})
    out = planner.step(pushed)
    np.testing.assert_allclose(mpc.waiting[1][1], held)  # the wait point did not move
    end = np.asarray(out.command.positions)[-1, 1]
    first = np.asarray(out.command.positions)[0, 1]
    assert first[1] < q[1, 1]  # ... its first step already turns back (a spline would go on)
    assert abs(end[1] - held[1]) < 0.002  # ... and within the horizon it is back


def test_rgbd_estimates_offset_keypoints_from_the_body_pose() -> None:
    from goc_framework import registry
    from goc_framework.perception.rgbd import RgbdPerception

    task = load_task("pick_and_pour")
    world = registry.create("env", "kinematic", cameras=True, num_cameras=2)
    obs = world.reset(task, 0)
    perception = RgbdPerception()
    perception.reset(task)  # the handle is an offset keypoint: accepted
    est = perception.observe(obs)
    assert np.linalg.norm(est.keypoints["handle"] - obs.keypoints["handle"]) < 0.002
    assert np.linalg.norm(est.keypoints["handle"] - est.keypoints["container"]) > 0.1


@pytest.mark.parametrize(
    ("tilt", "shift", "seen"),
    [(0.1, 0.0, True), (-1.2, 0.0, False), (2.1, 0.01, False), (2.1, 0.3, True)],
    ids=["upright-grip", "tilted-grip", "tilted-grip-off-centre", "tilted-elsewhere"],
)
def test_rgbd_does_not_measure_a_body_tilted_in_a_closed_gripper(tilt, shift, seen) -> None:
    # tilted, a cup's silhouette gives a centre 1-1.5 cm off: the planner carries it instead
    from goc_framework import registry
    from goc_framework.perception.rgbd import RgbdPerception

    task = load_task("pick_and_pour")
    world = registry.create("env", "kinematic", cameras=True, num_cameras=2)
    obs = world.reset(task, 0)
    q = np.array(obs.q, float)
    q[0, :3] = obs.keypoints["cup"] + np.array([0.0, shift, 0.0])
    q[0, 3] = tilt
    closed = np.array([True, False])
    perception = RgbdPerception()
    perception.reset(task)
    est = perception.observe(dataclasses.replace(obs, q=q, gripper_closed=closed))
    assert ("cup" in est.keypoints) is seen
    assert "container" in est.keypoints  # the other body is measured as before
    # open, the same gripper holds nothing: the cup is measured whatever the tilt
    est = perception.observe(dataclasses.replace(obs, q=q, gripper_closed=np.zeros(2, bool)))
    assert "cup" in est.keypoints

"""Tests of the kinematic world (plugins/goc_kinematic)."""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import Any

import numpy as np
import pytest
from goc_kinematic.world import KinematicWorld
from goc_test_helpers import SIZE, cube, make_task

from goc_framework.errors import ConfigError, GocError
from goc_framework.interfaces.world import Command
from goc_framework.model.constraints import Above, At, Height
from goc_framework.model.graph import Agent, KeypointSpec, TaskGraph


def v(*xs: float) -> np.ndarray:
    return np.array(xs, dtype=float)


def tower_task(goal: tuple = ()) -> TaskGraph:
    return make_task({"a": cube(0.0, -0.1), "b": cube(0.1, 0.0), "c": cube(-0.1, 0.0)}, goal=goal)


class Driver:
    """Drives a world with Commands that hold one target configuration per agent."""

    def __init__(self, world: KinematicWorld, obs: Any) -> None:
        self.world = world
        self.obs = obs
        self.target = obs.q.copy()
        self.close = obs.gripper_closed.copy()

    def send(self) -> Any:
        m = self.target.shape[0]
        cmd = Command(
            dt=self.world.control_dt,
            positions=self.target[None].copy(),
            velocities=np.zeros((1, m, 4)),
            gripper_close=self.close.copy(),
        )
        self.obs = self.world.step(cmd)
        return self.obs

    def move(self, j: int, xyz: Any, theta: float = 0.0, steps: int = 80) -> Any:
        self.target[j] = [*xyz, theta]
        for _ in range(steps):
            self.send()
        return self.obs

    def gripper(self, j: int, closed: bool) -> Any:
        self.close[j] = closed
        return self.send()

    def pick(self, j: int, xyz: Any) -> None:
        self.move(j, np.asarray(xyz) + v(0, 0, 0.1))
        self.move(j, xyz)
        self.gripper(j, True)
        self.move(j, np.asarray(xyz) + v(0, 0, 0.15))

    def place(self, j: int, xyz: Any) -> None:
        self.move(j, np.asarray(xyz) + v(0, 0, 0.1))
        self.move(j, xyz)
        self.gripper(j, False)
        self.move(j, np.asarray(xyz) + v(0, 0, 0.1))


def fresh(task: TaskGraph | None = None, seed: int = 0, **kwargs: Any) -> Driver:
    world = KinematicWorld(**kwargs)
    return Driver(world, world.reset(task or tower_task(), seed))


# ------------------------------------------------------------------------------- reset
def test_entry_point_loads_kinematic_world() -> None:
    (ep,) = [e for e in entry_points(group="goc_framework.envs") if e.name == "kinematic"]
    assert ep.load() is KinematicWorld
    assert KinematicWorld.name == "kinematic"


def test_reset_is_reproducible_by_seed_and_differs_across_seeds() -> None:
    task = make_task({"a": cube(0.0, 0.0, jitter=0.05), "b": cube(0.2, 0.0, jitter=0.05)})
    first = KinematicWorld().reset(task, 3).keypoints
    again = KinematicWorld().reset(task, 3).keypoints
    other = KinematicWorld().reset(task, 4).keypoints
    for name in ("a", "b"):
        np.testing.assert_array_equal(first[name], again[name])
    assert not np.allclose(first["a"], other["a"])


def test_jitter_is_bounded_and_footprints_do_not_overlap() -> None:
    task = make_task({"a": cube(0.0, 0.0, jitter=0.04), "b": cube(0.07, 0.0, jitter=0.04)})
    for seed in range(40):
        world = KinematicWorld()
        world.reset(task, seed)
        a, b = world.objects["a"], world.objects["b"]
        assert np.all(np.abs(a[:2] - [0.0, 0.0]) <= 0.04)
        assert np.all(np.abs(b[:2] - [0.07, 0.0]) <= 0.04)
        assert np.any(np.abs(a[:2] - b[:2]) >= SIZE - 1e-9), f"overlap at seed {seed}"
        assert a[2] == pytest.approx(SIZE / 2) and b[2] == pytest.approx(SIZE / 2)


def test_initial_scene_stacks_objects_on_what_is_below() -> None:
    objects = {
        "top": cube(0.0, 0.0, 0.3, size=0.04),
        "bottom": cube(0.0, 0.0, 0.0, size=0.06),
        "plate": cube(0.3, 0.0, 0.0, size=[0.1, 0.1, 0.02], kind="box"),
    }
    world = KinematicWorld(table_height=0.1, home_height=0.4)
    obs = world.reset(make_task(objects), 0)
    assert obs.keypoints["bottom"][2] == pytest.approx(0.1 + 0.03)
    assert obs.keypoints["top"][2] == pytest.approx(0.1 + 0.06 + 0.02)
    assert obs.keypoints["plate"][2] == pytest.approx(0.1 + 0.01)
    assert world.evaluate().success


def test_home_configurations_and_first_observation() -> None:
    obs = fresh().obs
    np.testing.assert_allclose(obs.q, [[0.0, -0.3, 0.2, 0.0], [0.0, 0.3, 0.2, 0.0]])
    assert obs.t == 0.0
    assert obs.qd.shape == (2, 4) and not obs.qd.any()
    assert obs.gripper_closed.tolist() == [False, False]
    assert set(obs.keypoints) == {"a", "b", "c"} and set(obs.keypoint_age.values()) == {0.0}


def test_agents_without_base_start_evenly_on_a_circle() -> None:
    agents = tuple(Agent(f"g{i}") for i in range(3))
    obs = fresh(make_task({"a": cube(0, 0)}, agents=agents)).obs
    np.testing.assert_allclose(np.linalg.norm(obs.q[:, :2], axis=1), 0.5)
    angles = np.sort(np.mod(np.arctan2(obs.q[:, 1], obs.q[:, 0]), 2 * np.pi))
    np.testing.assert_allclose(np.diff(angles), 2 * np.pi / 3)
    np.testing.assert_allclose(obs.q[:, 2], 0.2)


def test_fixed_keypoints_are_reported() -> None:
    kps = {
        "a": KeypointSpec("a", object="a"),
        "spot": KeypointSpec("spot", position=np.array([0.2, 0.1, 0.0])),
    }
    obs = fresh(make_task({"a": cube(0, 0)}, keypoints=kps)).obs
    np.testing.assert_array_equal(obs.keypoints["spot"], [0.2, 0.1, 0.0])


# ------------------------------------------------------------------------------- motion
def test_tracking_respects_limits_and_converges_to_a_fixed_target() -> None:
    d = fresh()
    v_max, a_max, dt = np.array([0.6, 0.6, 0.6, 2.0]), np.array([3.0, 3.0, 3.0, 10.0]), 0.05
    d.target[:] = [[0.4, 0.1, 0.05, 1.0], [-0.3, 0.5, 0.4, -0.5]]
    q, qd = d.obs.q.copy(), d.obs.qd.copy()
    peak = np.zeros((2, 4))
    for _ in range(120):
        obs = d.send()
        assert np.all(np.abs(obs.q - q) / dt <= v_max + 1e-9)
        assert np.all(np.abs(obs.qd) <= v_max + 1e-9)
        assert np.all(np.abs(obs.qd - qd) / dt <= a_max + 1e-9)
        peak = np.maximum(peak, np.abs(obs.qd))
        np.testing.assert_allclose(obs.q - q, obs.qd * dt, atol=1e-12)
        q, qd = obs.q.copy(), obs.qd.copy()
    np.testing.assert_allclose(obs.q, d.target, atol=1e-9)
    np.testing.assert_allclose(obs.qd, 0.0, atol=1e-9)
    np.testing.assert_allclose(peak.max(axis=0), v_max)  # the long moves saturate v_max
    assert obs.t == pytest.approx(120 * dt)


def test_a_reachable_next_sample_is_tracked_exactly() -> None:
    d = fresh()
    d.target = d.obs.q + np.array([[0.005, 0.0, 0.0, 0.0], [0.0, -0.005, 0.002, 0.02]])
    obs = d.send()
    np.testing.assert_allclose(obs.q, d.target, atol=1e-12)


def test_command_of_shape_m_by_4_and_longer_horizons_are_accepted() -> None:
    d = fresh()
    target = d.obs.q + v(0.005, 0.0, 0.0, 0.0)
    horizon = np.stack([target, target + 0.5, target + 1.0])
    close = np.zeros(2, dtype=bool)
    obs = d.world.step(Command(0.05, horizon, np.zeros_like(horizon), close))
    np.testing.assert_allclose(obs.q, target, atol=1e-12)
    obs = d.world.step(Command(0.05, target, np.zeros_like(target), close))
    np.testing.assert_allclose(obs.q, target, atol=1e-12)


@pytest.mark.parametrize(
    ("positions", "close", "match"),
    [
        (np.zeros((1, 3, 4)), np.zeros(2, bool), r"positions must have shape \(H, 2, 4\)"),
        (np.zeros((0, 2, 4)), np.zeros(2, bool), "positions"),
        (np.zeros((1, 2, 3)), np.zeros(2, bool), "positions"),
        (np.full((1, 2, 4), np.nan), np.zeros(2, bool), "non-finite"),
        (np.zeros((1, 2, 4)), np.zeros(3, bool), r"gripper_close must have shape \(2,\)"),
    ],
)
def test_bad_command_shapes_raise(positions: np.ndarray, close: np.ndarray, match: str) -> None:
    d = fresh()
    with pytest.raises(GocError, match=match):
        d.world.step(Command(0.05, positions, np.zeros_like(positions), close))


def test_step_before_reset_raises() -> None:
    cmd = Command(0.05, np.zeros((1, 2, 4)), np.zeros((1, 2, 4)), np.zeros(2, bool))
    with pytest.raises(GocError, match="reset"):
        KinematicWorld().step(cmd)
    with pytest.raises(GocError, match="reset"):
        KinematicWorld().evaluate()


def test_episode_is_deterministic_and_fast() -> None:
    def run(seed: int) -> np.ndarray:
        task = make_task({"a": cube(0.0, -0.1, jitter=0.03), "b": cube(0.1, 0.0, jitter=0.03)})
        world = KinematicWorld()
        obs = world.reset(task, seed)
        rng = np.random.default_rng(7)
        trace = []
        for k in range(300):
            target = obs.q + rng.uniform(-0.02, 0.02, size=(2, 4))
            close = np.array([(k // 50) % 2 == 1, (k // 70) % 2 == 1])
            obs = world.step(Command(0.05, target[None], np.zeros((1, 2, 4)), close))
            trace.append(np.concatenate([obs.q.ravel(), *obs.keypoints.values()]))
        return np.array(trace)

    np.testing.assert_array_equal(run(1), run(1))


# ----------------------------------------------------------------------------- grasping
def test_grasp_only_within_grasp_radius() -> None:
    d = fresh()
    a = d.obs.keypoints["a"]
    d.move(0, a + v(0.03, 0.0, 0.0))
    d.gripper(0, True)
    assert d.world.held_by["a"] is None and d.obs.gripper_closed[0]
    d.gripper(0, False)
    d.move(0, a + v(0.02, 0.0, 0.0))
    d.gripper(0, True)
    assert d.world.held_by == {"a": 0, "b": None, "c": None}


def test_grasp_picks_the_nearest_free_object() -> None:
    objects = {"far": cube(0.0, -0.1, size=0.02), "near": cube(0.021, -0.1, size=0.02)}
    d = fresh(make_task(objects), grasp_radius=0.05)
    d.move(0, d.obs.keypoints["near"] + v(-0.005, 0.0, 0.0))
    d.gripper(0, True)
    assert d.world.held_by == {"far": None, "near": 0}


def test_held_object_moves_rigidly_with_the_gripper() -> None:
    d = fresh()
    a = d.obs.keypoints["a"]
    grasp_at = a + v(0.01, 0.0, 0.005)
    d.move(0, grasp_at)
    d.gripper(0, True)
    offset = a - grasp_at
    for goal, theta in (([0.1, -0.2, 0.3], 0.0), ([-0.2, 0.1, 0.25], 1.2)):
        obs = d.move(0, goal, theta)
        np.testing.assert_allclose(obs.keypoints["a"], obs.q[0, :3] + offset, atol=1e-12)
        np.testing.assert_allclose(obs.q[0], [*goal, theta], atol=1e-9)
    assert d.world.held_by["a"] == 0


def test_release_drops_the_object_onto_the_table() -> None:
    d = fresh()
    d.pick(0, d.obs.keypoints["a"])
    d.move(0, [0.2, -0.2, 0.3], theta=0.7)
    obs = d.gripper(0, False)
    np.testing.assert_allclose(obs.keypoints["a"], [0.2, -0.2, SIZE / 2], atol=1e-12)
    assert d.world.held_by["a"] is None
    assert d.world.evaluate().success


def test_release_onto_another_cube_stacks_by_the_sum_of_sizes() -> None:
    objects = {"base": cube(0.0, -0.1, size=0.06), "small": cube(0.1, 0.0, size=0.04)}
    d = fresh(make_task(objects))
    d.pick(0, d.obs.keypoints["small"])
    # release 1 cm inside the lower cube's top and off-centre: it still lands on the top
    d.move(0, [0.01, -0.1, 0.06 + 0.02 - 0.01])
    obs = d.gripper(0, False)
    np.testing.assert_allclose(obs.keypoints["small"], [0.01, -0.1, 0.06 + 0.02], atol=1e-12)


def test_grasping_the_lower_cube_lets_the_upper_one_fall() -> None:
    objects = {"bottom": cube(0.0, -0.1), "top": cube(0.0, -0.1, 0.1)}
    d = fresh(make_task(objects))
    assert d.obs.keypoints["top"][2] == pytest.approx(1.5 * SIZE)
    d.move(0, d.obs.keypoints["bottom"])
    obs = d.gripper(0, True)
    assert d.world.held_by["bottom"] == 0
    assert obs.keypoints["top"][2] == pytest.approx(SIZE / 2)


# ---------------------------------------------------------------------------- evaluate
def stack_tower(d: Driver) -> None:
    a = d.obs.keypoints["a"]
    d.pick(0, d.obs.keypoints["b"])
    d.place(0, a + v(0, 0, SIZE))
    d.pick(1, d.obs.keypoints["c"])
    d.place(1, a + v(0, 0, 2 * SIZE))


def test_tower_built_through_commands_succeeds() -> None:
    goal = (Above("b", "a", height=SIZE), Above("c", "b", height=SIZE), Height("c", min=0.1))
    d = fresh(tower_task(goal))
    stack_tower(d)
    a = d.obs.keypoints["a"]
    np.testing.assert_allclose(d.obs.keypoints["c"], a + v(0, 0, 2 * SIZE), atol=1e-9)
    verdict = d.world.evaluate()
    assert verdict.success, verdict.reason
    assert verdict.reason == ""
    assert set(verdict.info["violations"]) == {repr(c) for c in goal}
    assert max(verdict.info["violations"].values()) == 0.0


def test_failing_goal_names_the_constraint_and_its_violation() -> None:
    goal = (Above("b", "a", height=SIZE), At("c", "a", offset=np.array([0.0, 0.0, 0.5])))
    d = fresh(tower_task(goal))
    stack_tower(d)
    verdict = d.world.evaluate()
    assert not verdict.success
    assert repr(goal[1]) in verdict.reason and "violated by" in verdict.reason
    violations = verdict.info["violations"]
    assert violations[repr(goal[0])] == 0.0
    assert violations[repr(goal[1])] == pytest.approx(0.5 - 2 * SIZE - 0.01)


def test_holding_an_object_fails_with_a_reason() -> None:
    d = fresh(tower_task())
    d.pick(1, d.obs.keypoints["b"])
    verdict = d.world.evaluate()
    assert not verdict.success
    assert verdict.reason == "object b is held by agent right"


def test_goal_with_unknown_keypoint_or_agent_operand_is_rejected() -> None:
    with pytest.raises(ConfigError, match="unknown keypoint 'nowhere'; valid: a, b, c"):
        fresh(tower_task((Above("a", "nowhere"),)))


# -------------------------------------------------------------------------- disturbances
def test_knock_out_detaches_and_lands_at_the_displacement() -> None:
    d = fresh()
    d.pick(0, d.obs.keypoints["b"])
    gripper = d.obs.q[0, :3].copy()
    event = d.world.disturb("knock_out", displacement=[0.1, 0.05])
    assert event["applied"] and event["agent"] == "left" and event["object"] == "b"
    np.testing.assert_allclose(
        event["position"], [gripper[0] + 0.1, gripper[1] + 0.05, SIZE / 2], atol=1e-12
    )
    assert event["t"] == pytest.approx(d.world.time)
    assert d.world.held_by["b"] is None
    obs = d.send()
    assert obs.gripper_closed[0]
    np.testing.assert_allclose(obs.keypoints["b"], event["position"])


def test_knock_out_default_lands_sideways_on_the_table() -> None:
    d = fresh()
    d.pick(1, d.obs.keypoints["c"])
    gripper = d.obs.q[1, :3].copy()
    event = d.world.disturb("knock_out")
    assert event["applied"] and event["agent"] == "right"
    shift = np.asarray(event["position"][:2]) - gripper[:2]
    assert np.linalg.norm(shift) == pytest.approx(0.15)
    # perpendicular to the base (0, 0.6) -> centre line
    assert shift[1] == pytest.approx(0.0, abs=1e-12)
    assert event["position"][2] == pytest.approx(SIZE / 2)


def test_knock_out_lands_on_top_of_an_object_below() -> None:
    d = fresh()
    a = d.obs.keypoints["a"]
    d.pick(0, d.obs.keypoints["b"])
    d.move(0, a + v(0, 0, 0.03))  # carried cube overlaps a's top
    event = d.world.disturb("knock_out", agent="left", displacement=[0.0, 0.0])
    np.testing.assert_allclose(event["position"], a + v(0, 0, SIZE), atol=1e-12)


def test_knock_out_with_nothing_held_is_not_applied() -> None:
    d = fresh()
    event = d.world.disturb("knock_out")
    assert event["applied"] is False and event["agent"] is None
    event = d.world.disturb("knock_out", agent=1)
    assert event["applied"] is False and event["agent"] == "right"


def test_move_object_by_position_and_delta() -> None:
    d = fresh()
    event = d.world.disturb("move_object", object="a", position=[0.3, 0.3, 0.5])
    assert event["applied"] and event["agent"] is None
    np.testing.assert_allclose(d.world.objects["a"], [0.3, 0.3, SIZE / 2])
    d.world.disturb("move_object", object="b", delta=[0.2, 0.3, 0.2])
    np.testing.assert_allclose(d.world.objects["b"], [0.3, 0.3, 1.5 * SIZE])
    assert d.world.evaluate().success


def test_move_object_detaches_a_held_object() -> None:
    d = fresh()
    d.pick(0, d.obs.keypoints["a"])
    event = d.world.disturb("move_object", object="a", delta=[0.0, 0.1, 0.0])
    assert event["agent"] == "left"
    assert d.world.held_by["a"] is None
    assert d.world.objects["a"][2] == pytest.approx(SIZE / 2)
    assert d.send().gripper_closed[0]


# --------------------------------------------------------------------------- bad inputs
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"control_dt": 0.0}, "control_dt"),
        ({"control_dt": "fast"}, "control_dt"),
        ({"v_max": (1.0, 1.0, 1.0)}, "v_max"),
        ({"v_max": (1.0, 1.0, -1.0, 1.0)}, r"v_max\[2\]"),
        ({"a_max": 3.0}, "a_max"),
        ({"grasp_radius": -0.01}, "grasp_radius"),
        ({"table_height": float("nan")}, "table_height"),
        ({"home_height": -0.1}, "home_height"),
        ({"home_inset": -1.0}, "home_inset"),
    ],
)
def test_bad_parameters_raise_config_error_naming_them(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        KinematicWorld(**kwargs)


def test_parameters_accept_lists() -> None:
    world = KinematicWorld(v_max=[1, 1, 1, 1], a_max=[2.0, 2.0, 2.0, 2.0])
    np.testing.assert_array_equal(world.v_max, 1.0)


def test_unknown_disturbance_lists_kinds() -> None:
    d = fresh()
    with pytest.raises(ConfigError, match="valid: knock_out, move_object"):
        d.world.disturb("earthquake")
    with pytest.raises(ConfigError, match="valid: agent, displacement"):
        d.world.disturb("knock_out", force=3.0)


def test_unknown_object_or_agent_lists_choices() -> None:
    d = fresh()
    with pytest.raises(ConfigError, match="valid: a, b, c"):
        d.world.disturb("move_object", object="zz", position=[0, 0, 0])
    with pytest.raises(ConfigError, match="exactly one"):
        d.world.disturb("move_object", object="a")
    with pytest.raises(ConfigError, match="valid: left, right"):
        d.world.disturb("knock_out", agent="middle")
    with pytest.raises(ConfigError, match="out of range"):
        d.world.disturb("knock_out", agent=5)


def test_keypoint_of_a_missing_object_lists_scene_objects() -> None:
    kps = {"a": KeypointSpec("a", object="ghost")}
    with pytest.raises(ConfigError, match="scene objects: x, y"):
        fresh(make_task({"x": cube(0, 0), "y": cube(0.2, 0)}, keypoints=kps))


def test_task_without_scene_but_object_keypoints_is_rejected() -> None:
    kps = {"a": KeypointSpec("a", object="a")}
    with pytest.raises(ConfigError, match=r"needs `scene.objects`"):
        fresh(make_task(None, keypoints=kps))


@pytest.mark.parametrize(
    ("entry", "match"),
    [
        ({"kind": "sphere", "size": 0.05, "position": [0, 0, 0]}, "valid: box, cube, cup"),
        ({"kind": "cube", "size": [0.05, 0.05], "position": [0, 0, 0]}, "size"),
        ({"kind": "cube", "size": -0.05, "position": [0, 0, 0]}, "size"),
        ({"kind": "cube", "size": 0.05}, "position"),
        ({"kind": "cube", "size": 0.05, "position": [0, 0, 0], "jitter": -1}, "jitter"),
    ],
)
def test_bad_scene_objects_raise(entry: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        fresh(make_task({"a": entry}))

"""The ``relocate`` disturbance: the pure draw, the kinematic world, and ``disturbance=mix``."""

from __future__ import annotations

import numpy as np
import pytest
from goc_kinematic.world import KinematicWorld
from goc_test_helpers import SIZE, cube, make_task
from hydra import compose

from goc_framework.errors import ConfigError, GocError
from goc_framework.experiments.episode import run_episode
from goc_framework.experiments.run import build, disturbances
from goc_framework.model.graph import Agent
from goc_framework.worlds import relocation
from goc_framework.worlds.relocation import Relocation, draw_spot, pick_body, untouched

LEFT = Agent("left", base=np.array([0.0, -0.6, 0.0]), reach=0.85)
RIGHT = Agent("right", base=np.array([0.0, 0.6, 0.0]), reach=0.85)
REGION = [[-0.3, -0.3], [0.2, 0.3]]


def centres() -> dict[str, np.ndarray]:
    return {"a": np.array([0.0, -0.2, 0.02]), "b": np.array([0.1, 0.2, 0.02])}


# ---------------------------------------------------------------------------- the draw
def test_drawn_spots_meet_every_condition() -> None:
    rng = np.random.default_rng(0)
    spec = Relocation.from_params(REGION, 0.2, 0.1)
    goal = np.array([0.0, 0.0, 0.02])
    for _ in range(300):
        xy = draw_spot(rng, "a", centres(), (LEFT, RIGHT), spec, [goal])
        assert np.all(xy >= spec.region[0]) and np.all(xy <= spec.region[1])
        assert np.linalg.norm(xy - centres()["a"][:2]) >= 0.2
        assert np.linalg.norm(xy - centres()["b"][:2]) >= 0.1
        assert np.linalg.norm(xy - goal[:2]) >= 0.1
        point = np.array([*xy, 0.02])
        assert min(np.linalg.norm(point - LEFT.base), np.linalg.norm(point - RIGHT.base)) <= 0.85


def test_spots_cover_the_region_outside_one_agents_reach() -> None:
    """The draw is uniform over the allowed area, not over one agent's reach."""
    rng = np.random.default_rng(1)
    spec = Relocation.from_params(REGION, 0.0, 0.0)
    xy = np.array([draw_spot(rng, "a", centres(), (LEFT, RIGHT), spec) for _ in range(2000)])
    beyond_left = np.linalg.norm(np.c_[xy, np.full(len(xy), 0.02)] - LEFT.base, axis=1) > 0.85
    # the area beyond the left arm's reach is about 14 % of the rectangle
    assert 0.08 < beyond_left.mean() < 0.2
    assert abs(xy[:, 0].mean() - (-0.05)) < 0.02


def test_draws_repeat_with_the_seed() -> None:
    spec = Relocation.from_params(REGION)
    a = [draw_spot(np.random.default_rng(7), "a", centres(), (LEFT,), spec) for _ in range(2)]
    np.testing.assert_array_equal(a[0], a[1])


def test_only_the_unreached_region_left_raises() -> None:
    far = Relocation.from_params([[2.0, 2.0], [2.5, 2.5]])
    with pytest.raises(GocError, match=r"no spot for 'a'.*reach"):
        draw_spot(np.random.default_rng(0), "a", centres(), (LEFT, RIGHT), far)


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ((None,), "needs `region`"),
        (([0.0, 0.0, 1.0, 1.0],), r"\[\[x_min, y_min\], \[x_max, y_max\]\]"),
        (([[0.2, 0.0], [0.1, 1.0]],), "x_min < x_max"),
        (("east",), "must be"),
        ((REGION, -0.1), "min_shift"),
        ((REGION, 0.1, -1.0), "clearance"),
    ],
)
def test_bad_parameters_raise_naming_them(params: tuple, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        Relocation.from_params(*params)


def test_untouched_bodies_are_free_and_where_they_started() -> None:
    start = centres()
    now = {"a": start["a"] + [0.0, 0.0, 0.005], "b": start["b"] + [0.05, 0.0, 0.0]}
    assert untouched(now, start, held=set()) == ["a"]
    assert untouched(now, start, held={"a"}) == []


def test_pick_body_names_unknown_objects() -> None:
    rng = np.random.default_rng(0)
    assert pick_body(rng, [], None, ["a"]) is None
    assert pick_body(rng, ["a"], "b", ["a", "b"]) == "b"
    with pytest.raises(ConfigError, match="unknown object 'zz'; valid: a, b"):
        pick_body(rng, ["a"], "zz", ["a", "b"])


# --------------------------------------------------------------------- kinematic world
def world_and_task(seed: int = 0) -> tuple[KinematicWorld, object]:
    task = make_task(
        {"a": cube(0.0, -0.2), "b": cube(0.1, 0.2), "c": cube(-0.2, 0.0)}, agents=(LEFT, RIGHT)
    )
    world = KinematicWorld()
    world.reset(task, seed)
    return world, task


def test_kinematic_relocate_moves_an_untouched_body_onto_the_table() -> None:
    world, _ = world_and_task()
    before = {n: c.copy() for n, c in world.objects.items()}
    event = world.disturb("relocate", region=REGION)
    name = event["object"]
    assert event["applied"] and event["kind"] == "relocate" and name in before
    moved = world.objects[name]
    assert moved[2] == pytest.approx(SIZE / 2)
    assert np.linalg.norm(moved[:2] - before[name][:2]) >= relocation.MIN_SHIFT
    assert all(np.array_equal(world.objects[n], before[n]) for n in before if n != name)
    # the same seed moves the same body to the same spot
    again, _ = world_and_task()
    assert again.disturb("relocate", region=REGION)["position"] == event["position"]


def test_the_spot_does_not_depend_on_how_many_bodies_were_untouched() -> None:
    """Two planners on one seed meet the same relocation, however far each has got."""
    one, _ = world_and_task(seed=4)
    chosen = one.disturb("relocate", region=REGION, object="c")
    other, _ = world_and_task(seed=4)
    for name in ("a", "b"):  # touched: nudged 2 cm, so only c is left to draw
        other.disturb("move_object", object=name, delta=[0.02, 0.0, 0.0])
    drawn = other.disturb("relocate", region=REGION)
    assert drawn["object"] == "c"
    np.testing.assert_allclose(drawn["position"], chosen["position"])


def test_kinematic_relocate_skips_moved_bodies_and_is_not_applied_when_none_is_left() -> None:
    world, _ = world_and_task()
    moved = [world.disturb("relocate", region=REGION)["object"] for _ in range(3)]
    assert sorted(moved) == ["a", "b", "c"]
    event = world.disturb("relocate", region=REGION)
    assert event["applied"] is False and event["object"] == ""


def test_kinematic_relocate_rejects_unknown_parameters_and_objects() -> None:
    world, _ = world_and_task()
    with pytest.raises(ConfigError, match="valid: clearance, min_shift, object, region"):
        world.disturb("relocate", region=REGION, speed=1.0)
    with pytest.raises(ConfigError, match="unknown object 'zz'"):
        world.disturb("relocate", region=REGION, object="zz")
    with pytest.raises(ConfigError, match="needs `region`"):
        world.disturb("relocate")


# ------------------------------------------------------------------------------- mix
def test_mix_config_lists_its_disturbances(hydra_configs) -> None:
    cfg = compose("config", overrides=["disturbance=mix"])
    parts = build(cfg)
    assert [d.kind for d in parts["disturbances"]] == ["knock_out", "relocate"]
    assert parts["disturbances"][1].params["region"] == REGION


@pytest.mark.parametrize(
    ("dist", "match"),
    [
        ({"kind": "mix"}, "non-empty list"),
        ({"kind": "mix", "items": []}, "non-empty list"),
        ({"kind": "mix", "items": [{"kind": "knock_out"}], "delay": 1.0}, "keys delay"),
        ({"kind": "mix", "items": [{"kind": "mix", "items": []}]}, r"items\[0\].*not a mix"),
        ({"kind": "mix", "items": [{"kind": "knock_out", "at": 1}]}, r"items\[0\].*valid keys"),
    ],
)
def test_bad_mix_raises_naming_the_entry(dist: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        disturbances(dist)


def test_block_stacking_recovers_from_the_mix_in_the_kinematic_world(hydra_configs) -> None:
    """Both disturbances fire; GoC-MPC still stacks the tower (judged by the world)."""
    cfg = compose("config", overrides=["disturbance=mix", "seed=1"])
    parts = build(cfg)
    result = run_episode(
        parts["world"],
        parts["perception"],
        parts["planner"],
        parts["task"],
        1,
        60.0,
        parts["disturbances"],
    )
    fired = [e for e in result.events if e.get("type") == "disturbance"]
    assert [e["kind"] for e in fired] == ["knock_out", "relocate"]
    assert all(e["applied"] for e in fired)
    assert result.metrics["success"], result.metrics["reason"]

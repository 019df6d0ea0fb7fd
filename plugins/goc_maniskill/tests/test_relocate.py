"""The ``relocate`` disturbance in the ManiSkill world: where the body lands, what may move."""

from __future__ import annotations

import numpy as np
import pytest

from goc_framework.errors import ConfigError
from goc_framework.interfaces.world import Command
from goc_framework.worlds.relocation import MIN_SHIFT

REGION = [[-0.3, -0.3], [0.2, 0.3]]


def centres(world) -> dict[str, np.ndarray]:
    return {n: np.asarray(a.pose.p[0].cpu(), float) for n, a in world.binding.objects.items()}


def test_relocate_puts_one_untouched_cube_down_in_the_region(stacking_world):
    world, task = stacking_world
    try:
        q = world.reset(task, 0).q
        hold = Command(world.control_dt, q[None], np.zeros_like(q)[None], np.zeros(len(q), bool))
        before = centres(world)
        event = world.disturb("relocate", region=REGION)
        name = event["object"]
        assert event["applied"] and event["kind"] == "relocate" and name in before
        for _ in range(20):  # let it settle on the table
            world.step(hold)
        after = centres(world)
        lo, hi = np.asarray(REGION)
        assert np.all(after[name][:2] >= lo - 0.01) and np.all(after[name][:2] <= hi + 0.01)
        assert np.linalg.norm(after[name][:2] - before[name][:2]) >= MIN_SHIFT - 0.01
        assert after[name][2] == pytest.approx(before[name][2], abs=0.005)
        for other in set(before) - {name}:
            np.testing.assert_allclose(after[other], before[other], atol=0.005)
        # a body once moved is no longer untouched: the next draws take the others
        second = world.disturb("relocate", region=REGION)["object"]
        third = world.disturb("relocate", region=REGION)["object"]
        assert sorted([name, second, third]) == sorted(before)
        assert world.disturb("relocate", region=REGION)["applied"] is False
        with pytest.raises(ConfigError, match="unknown object 'purple'; valid: blue"):
            world.disturb("relocate", region=REGION, object="purple")
        with pytest.raises(ConfigError, match="needs `region`"):
            world.disturb("relocate")
    finally:
        world.reset(task, 0)


def test_the_same_seed_draws_the_same_relocation(stacking_world):
    world, task = stacking_world
    try:
        world.reset(task, 3)
        first = world.disturb("relocate", region=REGION)
        world.reset(task, 3)
        again = world.disturb("relocate", region=REGION)
        assert (first["object"], first["position"]) == (again["object"], again["position"])
    finally:
        world.reset(task, 0)

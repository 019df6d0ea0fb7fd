"""ManiSkill fixtures: one env per module (building one takes about a second)."""

from __future__ import annotations

import pytest

pytest.importorskip("mani_skill", reason="mani-skill is installed by `make setup`")


@pytest.fixture(scope="module")
def stacking_world():
    """A ManiSkill world reset on the block-stacking task (seed 0)."""
    from goc_maniskill.world import ManiSkillWorld

    from goc_framework.model.task_file import load_task

    world = ManiSkillWorld()
    task = load_task("block_stacking")
    world.reset(task, 0)
    yield world, task
    world.close()

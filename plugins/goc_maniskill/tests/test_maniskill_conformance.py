"""The framework's world suite on ``env=maniskill`` (block stacking; a few resets, slow).

ManiSkill's world checks ``command.positions`` but neither ``command.velocities`` (it
interpolates the positions only) nor the shape of ``command.gripper_close`` (a ``reshape``
raises ``ValueError``, not a ``GocError`` naming the field): those two shape checks are
expected failures until it does (strict: they fail once it checks).
"""

import pytest

from goc_framework.testing import world_suite

pytestmark = pytest.mark.slow

TestManiSkillWorld = world_suite(
    "maniskill",
    known_gaps={
        "velocities": "goc_maniskill.world.ManiSkillWorld.step does not check velocities",
        "gripper_close": "ManiSkillWorld.step reshapes gripper_close: ValueError, no field",
    },
)

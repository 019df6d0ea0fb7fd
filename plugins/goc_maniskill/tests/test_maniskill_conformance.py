"""The framework's world suite on ``env=maniskill`` (block stacking; a few resets, slow)."""

import pytest

from goc_framework.testing import world_suite

pytestmark = pytest.mark.slow

TestManiSkillWorld = world_suite("maniskill")

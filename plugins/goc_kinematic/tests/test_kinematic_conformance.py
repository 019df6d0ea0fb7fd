"""The framework's world suite on ``env=kinematic`` (goc_framework.testing.world_suite)."""

from goc_framework.testing import world_suite

TestKinematicWorld = world_suite("kinematic")

"""The framework's world suite on ``env=replay``, over the sample recording of block stacking.

A replay plays back what was recorded and applies no command, so it does not check a
command's shapes either: the three shape checks are expected failures (strict).
"""

from pathlib import Path

from goc_bag.samples import sample

from goc_framework.testing import world_suite

BAG = Path(sample("block_stacking.mcap"))
WHY = "env=replay applies no command, so it does not check the command's shapes"

TestReplayWorld = world_suite(
    "replay",
    path=str(BAG),
    known_gaps=dict.fromkeys(("positions", "velocities", "gripper_close"), WHY),
)

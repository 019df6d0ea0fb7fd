"""Writes goc-bag's sample real_robot/block_stacking: the realsense bag laid out as a real cell.

The content of ``tests/data/realsense/block_stacking.mcap`` (kinematic block stacking, one
96 x 96 camera) rewritten with rosbags' own writer as the ROS 2 RealSense driver and
``robot_state_publisher`` record a cell of two Pandas (``plugins/goc_bag/tests/
real_layout.py``): wall-clock stamps, jpeg colour on ``.../image_raw/compressed``,
``compressedDepth`` stamped 6 ms after its colour frame, the driver's vendor topics, and the
arms as prefixed Panda joint states only (``left_panda_joint1``, ..., finger joints). The
worked example of docs/perception.md replays it. Run: ``python tools/make_real_robot_bag.py``.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "plugins" / "goc_bag" / "tests"))

from real_layout import Layout, read_source, write_real_bag  # noqa: E402

OUT = ROOT / "plugins" / "goc_bag" / "src" / "goc_bag" / "samples" / "real_robot" / "block_stacking"
LAYOUT = Layout(
    color="jpeg",
    depth="compressedDepth",
    depth_lag_ns=6_000_000,
    epoch_ns=1_766_000_000 * 10**9,
    arm="urdf",
)


def main() -> int:
    """Write the bag (replacing an older one)."""
    if OUT.exists():
        shutil.rmtree(OUT)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    write_real_bag(read_source(ROOT / "tests/data/realsense/block_stacking.mcap"), OUT, LAYOUT)
    size = sum(p.stat().st_size for p in OUT.iterdir())
    sys.stdout.write(f"{OUT}: {size / 1e6:.2f} MB\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

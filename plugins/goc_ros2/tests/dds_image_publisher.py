"""Child process of ``test_dds.py``: publishes ``sensor_msgs/Image`` frames on loopback.

``python dds_image_publisher.py DOMAIN TOPIC COUNT QOS``: waits (at most 10 s) until a
reader matches, publishes COUNT 256x256 rgb8 frames stamped 1..COUNT [ms] at 50 Hz, prints
``published COUNT``, then stays until its stdin closes (at most 30 s) so that the reader
gets everything, and exits.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from goc_bag import messages as msg
from goc_ros2.dds import Bus

MATCH_TIMEOUT_S = 10.0
LINGER_TIMEOUT_S = 30.0
PERIOD_S = 0.02


def wait_matched(bus: Bus, topic: str, timeout_s: float) -> bool:
    """Whether a reader of ``topic`` matched within ``timeout_s`` [s]."""
    deadline = time.monotonic() + timeout_s
    while bus.matched(topic) < 1:
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def main(domain_id: int, topic: str, count: int, qos: str) -> int:
    """Publish ``count`` frames; 2 if no reader matched."""
    rng = np.random.default_rng(0)
    with Bus(domain_id, loopback=True) as bus:
        publisher = bus.publisher(topic, msg.IMAGE, qos)
        if not wait_matched(bus, topic, MATCH_TIMEOUT_S):
            print("no reader matched", flush=True)
            return 2
        for i in range(1, count + 1):
            pixels = rng.integers(0, 256, (256, 256, 3), dtype=np.uint8)
            publisher.publish(msg.image(pixels, "rgb8", i * 1_000_000, "camera"))
            time.sleep(PERIOD_S)
        print(f"published {count}", flush=True)
        deadline = time.monotonic() + LINGER_TIMEOUT_S
        while sys.stdin.read(1) and time.monotonic() < deadline:
            pass
    return 0


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), sys.argv[4]))

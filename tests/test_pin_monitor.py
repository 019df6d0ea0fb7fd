"""The cycle's unreachable-node check, run again only when what it reads changes.

The oracle is :func:`unreachable_pin` itself, called on the same inputs.
"""

from __future__ import annotations

import numpy as np
from test_workspace_infeasible import _move_task

from goc_framework.model.task_file import load_task
from goc_framework.planning.assignment.reachability import (
    PIN_MOVED,
    PinMonitor,
    unreachable_pin,
)

R = ("grasp", "place")


def keypoints(box: list[float]) -> dict[str, np.ndarray]:
    return {"box": np.array(box), "goal": np.array([0.0, 0.0, 0.02])}


def test_the_verdict_is_the_checks_and_stands_while_nothing_moves() -> None:
    task = load_task(_move_task([0.3, 0.0, 0.02], [0.0, 0.0, 0.02]))
    monitor = PinMonitor()
    kps = keypoints([0.3, 0.0, 0.02])
    for _ in range(5):
        assert monitor.check(task, R, (0,), kps, {}) is None
    assert monitor.checks == 1
    # far out of both arms' reach (0.85 m around y = +-0.6): the node is named at once
    pushed = keypoints([1.5, 0.0, 0.02])
    got = monitor.check(task, R, (0,), pushed, {})
    want = unreachable_pin(task, R, (0,), pushed, {})
    assert got is not None and want is not None and got.node == want.node == "grasp"
    assert monitor.checks == 2


def test_a_read_keypoint_moved_past_the_tolerance_is_checked_again() -> None:
    task = load_task(_move_task([0.3, 0.0, 0.02], [0.0, 0.0, 0.02]))
    monitor = PinMonitor()
    monitor.check(task, R, (0,), keypoints([0.3, 0.0, 0.02]), {})
    monitor.check(task, R, (0,), keypoints([0.3 + PIN_MOVED / 2, 0.0, 0.02]), {})
    assert monitor.checks == 1
    monitor.check(task, R, (0,), keypoints([0.3 + 2 * PIN_MOVED, 0.0, 0.02]), {})
    assert monitor.checks == 2


def test_a_change_of_r_the_assignment_or_an_offset_is_checked_again() -> None:
    task = load_task(_move_task([0.3, 0.0, 0.02], [0.0, 0.0, 0.02]))
    monitor = PinMonitor()
    kps = keypoints([0.3, 0.0, 0.02])
    monitor.check(task, R, (0,), kps, {})
    monitor.check(task, R, (1,), kps, {})
    assert monitor.checks == 2
    monitor.check(task, ("place",), (1,), kps, {"box": np.zeros(3)})
    monitor.check(task, ("place",), (1,), kps, {"box": np.array([0.0, 0.0, 0.01])})
    assert monitor.checks == 4
    got = monitor.check(task, ("place",), (1,), kps, {"box": np.array([0.0, 0.0, 0.01])})
    assert monitor.checks == 4
    assert got == unreachable_pin(task, ("place",), (1,), kps, {"box": np.array([0.0, 0.0, 0.01])})

"""The kinematic world's success check: nothing held, everything at rest, the goal holds."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from goc_framework.errors import ConfigError, choices
from goc_framework.interfaces.world import Evaluation
from goc_framework.model.constraints import Constraint

GOAL_TOL = 1e-9
"""A goal constraint holds when ``max phi <= GOAL_TOL``."""


def check_goal(goal: Sequence[Constraint], keypoints: Mapping[str, object]) -> None:
    """Ensure every goal constraint reads only known keypoints.

    Raises:
        ConfigError: An operand is not a keypoint, or names an unknown keypoint.
    """
    for c in goal:
        for op in c.operands:
            if op.kind != "keypoint":
                raise ConfigError(
                    f"goal constraint {c!r}: the kinematic world judges keypoint "
                    f"operands only, got {op.kind}:{op.ref}"
                )
            if op.ref not in keypoints:
                raise ConfigError(
                    f"goal constraint {c!r}: unknown keypoint {op.ref!r}; "
                    f"valid: {choices(keypoints)}"
                )


def judge(
    goal: Sequence[Constraint],
    keypoints: Mapping[str, np.ndarray],
    held: Sequence[tuple[str, str]],
    unsettled: Sequence[str],
) -> Evaluation:
    """The verdict on the true state.

    Args:
        goal: The task's goal constraints (keypoint operands only).
        keypoints: Keypoint name -> true position [m].
        held: ``(object, agent name)`` for every held object.
        unsettled: Free objects that are not resting on a support.

    Returns:
        Success iff nothing is held, nothing is unsettled and every constraint holds; the
        reason names the first failure. ``info["violations"]``: ``repr(c)`` -> violation.
    """
    violations: dict[str, float] = {}
    failing = ""
    for c in goal:
        z = np.concatenate([keypoints[op.ref] for op in c.operands]) if c.operands else np.zeros(0)
        phi = c.value(z)
        worst = float(phi.max()) if phi.size else 0.0
        violations[repr(c)] = max(violations.get(repr(c), 0.0), max(0.0, worst))
        if not failing and worst > GOAL_TOL:
            failing = f"goal {c!r} violated by {worst:.4g}"
    info = {"violations": violations}
    if held:
        obj, agent = held[0]
        return Evaluation(False, f"object {obj} is held by agent {agent}", info)
    if unsettled:
        return Evaluation(False, f"object {unsettled[0]} is not at rest on a support", info)
    if failing:
        return Evaluation(False, failing, info)
    return Evaluation(True, "", info)

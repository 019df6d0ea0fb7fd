"""Disturbances of the kinematic world: knocking a held object out, moving an object."""

from __future__ import annotations

import numpy as np

from goc_framework.worlds.relocation import PARAMETERS as RELOCATE
from goc_kinematic.motion import sideways
from goc_kinematic.state import State

DISTURBANCES: dict[str, tuple[str, ...]] = {
    "knock_out": ("agent", "displacement"),
    "move_object": ("object", "position", "delta"),
    "relocate": RELOCATE,
}
"""Disturbance kind -> its parameters."""
KNOCK_DISTANCE = 0.15
"""Default horizontal distance a knocked-out object lands from its gripper [m]."""


def knock_out(state: State, j: int, displacement: np.ndarray | None) -> str:
    """Knock the object out of gripper ``j``; it lands at the gripper's ``x, y`` + displacement.

    The gripper stays closed but empty. The object falls from above everything, so it
    lands on top of whatever is at its new footprint (or the table).

    Args:
        state: The world state (changed in place).
        j: Agent index.
        displacement: ``(2,)`` landing offset from the gripper [m]; ``None`` for
            :data:`KNOCK_DISTANCE` sideways to the agent's base -> centre line.

    Returns:
        The knocked-out object, or ``""`` when agent ``j`` holds nothing.
    """
    held = state.held_by_agent(j)
    if not held:
        return ""
    shift = sideways(state.bases[j], KNOCK_DISTANCE) if displacement is None else displacement
    name = held[0]
    state.detach(name)
    body = state.bodies[name]
    above = max(b.top for b in state.bodies.values()) + body.half[2]
    body.centre = np.array([*(state.q[j, :2] + shift), above])
    state.settle()
    return name


def move_object(state: State, name: str, centre: np.ndarray) -> int | None:
    """Put object ``name`` at ``centre`` [m] (detached if held) and drop it onto its support.

    Args:
        state: The world state (changed in place).
        name: Object name.
        centre: ``(3,)`` new centre before the drop [m].

    Returns:
        The index of the agent that held it, or ``None``.
    """
    holder = state.detach(name)
    state.bodies[name].centre = np.asarray(centre, dtype=float).copy()
    state.settle()
    return holder

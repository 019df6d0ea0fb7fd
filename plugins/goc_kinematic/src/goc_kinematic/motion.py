"""Gripper motion: home configurations and the velocity/acceleration-limited tracking law."""

from __future__ import annotations

import numpy as np

from goc_framework.model.graph import Agent

CIRCLE_RADIUS = 0.5
"""Radius of the circle agents without a base are placed on [m]."""


def track(
    q: np.ndarray,
    qd: np.ndarray,
    target: np.ndarray,
    v_max: np.ndarray,
    a_max: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One step of tracking ``target`` (the configuration wanted at ``t + dt``).

    ``v* = clip((target - q) / dt, -v_max, v_max)``,
    ``v = qd + clip(v* - qd, -a_max dt, a_max dt)``, ``q' = q + v dt``, per component.

    Args:
        q: ``(M, 4)`` configurations ([m], [rad]).
        qd: ``(M, 4)`` velocities ([m/s], [rad/s]).
        target: ``(M, 4)`` configurations to reach at ``t + dt``.
        v_max: ``(4,)`` velocity limits.
        a_max: ``(4,)`` acceleration limits.
        dt: Step [s].

    Returns:
        The new configurations and velocities, each ``(M, 4)``.
    """
    wanted = np.clip((target - q) / dt, -v_max, v_max)
    v = qd + np.clip(wanted - qd, -a_max * dt, a_max * dt)
    return q + v * dt, v


def home_configurations(
    agents: tuple[Agent, ...], home_height: float, home_inset: float
) -> tuple[np.ndarray, np.ndarray]:
    """Initial configurations and the effective base of every agent.

    An agent with a base starts ``home_inset`` [m] from it horizontally toward the table
    centre ``(0, 0)`` (never past the centre). Agents without a base start evenly on a circle
    of radius :data:`CIRCLE_RADIUS` (agent ``j`` at angle ``2 pi j / M``); their effective
    base lies ``home_inset`` further out on the same ray. All start at ``z = home_height``
    with ``theta = 0``.

    Args:
        agents: The task's agents.
        home_height: Initial gripper height [m].
        home_inset: Horizontal distance from the base toward the centre [m].

    Returns:
        ``(M, 4)`` configurations and ``(M, 2)`` base positions [m].
    """
    m = len(agents)
    q = np.zeros((m, 4))
    bases = np.zeros((m, 2))
    for j, agent in enumerate(agents):
        if agent.base is not None:
            base = np.asarray(agent.base, dtype=float).reshape(-1)[:2]
            dist = float(np.linalg.norm(base))
            step = min(home_inset, dist)
            xy = base - step * base / dist if dist > 0 else base.copy()
        else:
            angle = 2.0 * np.pi * j / m
            ray = np.array([np.cos(angle), np.sin(angle)])
            xy = CIRCLE_RADIUS * ray
            base = (CIRCLE_RADIUS + home_inset) * ray
        bases[j] = base
        q[j, :2] = xy
        q[j, 2] = home_height
    return q, bases


def sideways(base: np.ndarray, magnitude: float) -> np.ndarray:
    """A horizontal vector of ``magnitude`` [m] perpendicular to the base -> centre direction.

    It points to the left of an agent facing the table centre from ``base``; ``(0, magnitude)``
    when the base is at the centre.
    """
    dist = float(np.linalg.norm(base))
    if dist <= 1e-12:
        return np.array([0.0, magnitude])
    inward = -np.asarray(base, dtype=float) / dist
    return magnitude * np.array([-inward[1], inward[0]])

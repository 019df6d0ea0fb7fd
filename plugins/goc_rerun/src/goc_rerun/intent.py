"""What a planner intends in a cycle, read from the planner and the cycle's solver calls.

GoC-MPC (``goc_mpc``): the waypoints of the current assignment (its chosen candidate), the
timed spline of each agent (rebuilt from the cycle's timing problem and solution, exactly
as the planner builds it), the points of its rows that are not nodes (wait, park, home,
approach) and the horizon (the command). The ReKep-style baseline (``rekep``): its stage,
its subgoal and the polylines it follows. Any other planner: the horizon alone. Nothing
here calls a solver or changes a planner's state.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from goc_framework.interfaces.world import Command, Observation
from goc_framework.planning.agent_rows import HOME, PARK, WAIT
from goc_framework.planning.splines import HermiteSpline, SplineError

SPLINE_SAMPLES = 40
"""Samples drawn along each agent's spline."""
MARKERS = (WAIT, PARK, HOME)
"""Row keys drawn as wait / park / home points."""


@dataclass
class AgentIntent:
    """One agent's intention in a cycle (empty arrays where the planner has none).

    Attributes:
        waypoints: ``(K, 3)`` waypoints of its nodes [m].
        nodes: The node of each waypoint.
        spline: ``(S, 3)`` samples of its timed spline [m].
        spline_duration: The spline's duration [s] (0 without one).
        markers: ``(P, 3)`` its wait, park or home points [m].
        marker_labels: What each marker is (``<wait>``, ...) and when it is reached.
        horizon: ``(H + 1, 3)`` its horizon trajectory from where it is [m].
    """

    waypoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    nodes: list[str] = field(default_factory=list)
    spline: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    spline_duration: float = 0.0
    markers: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    marker_labels: list[str] = field(default_factory=list)
    horizon: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


@dataclass
class Intent:
    """Every agent's intention, and the planner's stage where it has stages.

    Attributes:
        agents: Per agent.
        stage: The baseline's current stage (``"3: place_red by left"``), else ``""``.
    """

    agents: list[AgentIntent]
    stage: str = ""


def horizon_paths(obs: Observation, command: Command) -> list[np.ndarray]:
    """Per agent, its position followed by the command's samples ``(H + 1, 3)`` [m]."""
    q = np.asarray(obs.q, float)
    pos = np.asarray(command.positions, float)
    return [np.vstack([q[j, :3], pos[:, j, :3]]) for j in range(len(q))]


def intent_of(
    planner: Any,
    obs: Observation,
    command: Command,
    solves: Mapping[str, Sequence[tuple[Any, Any]]],
    agent_names: Sequence[str],
) -> Intent:
    """What ``planner`` intends after the cycle that planned from ``obs``.

    Args:
        planner: The planner (after its step).
        obs: The observation it planned from.
        command: Its command.
        solves: The cycle's solver calls per slot.
        agent_names: The task's agents (for the baseline's stage text).
    """
    agents = [AgentIntent(horizon=h) for h in horizon_paths(obs, command)]
    intent = Intent(agents)
    mpc = getattr(planner, "mpc", None)
    if mpc is not None:
        _goc_waypoints(mpc, agents)
        _goc_splines(mpc, solves.get("timing", ()), agents)
    elif hasattr(planner, "stages"):
        intent.stage = _rekep(planner, agents, agent_names)
    return intent


def _goc_waypoints(mpc: Any, agents: list[AgentIntent]) -> None:
    """The chosen candidate's waypoints, per agent, with their nodes."""
    cand = getattr(mpc, "cand", None)
    if cand is None or getattr(cand, "solution", None) is None:
        return
    wps = cand.problem.waypoints(cand.solution.w)
    for j, (w, path) in enumerate(zip(wps, cand.paths.paths, strict=False)):
        if j < len(agents) and len(w):
            agents[j].waypoints = np.asarray(w, float)[:, :3]
            agents[j].nodes = [str(v) for v in path][: len(w)]


def _goc_splines(mpc: Any, timing: Sequence[tuple[Any, Any]], agents: list[AgentIntent]) -> None:
    """Each agent's spline from the cycle's last timing solve, and its marked points."""
    if not timing:
        return
    problem, sol = timing[-1]
    arrivals = getattr(mpc, "arrivals", {})
    for j, (points, v, tau) in enumerate(
        zip(problem.points, sol.velocities, sol.taus, strict=False)
    ):
        if j >= len(agents):
            break
        try:
            spline = HermiteSpline(np.asarray(points), np.asarray(v), np.asarray(tau))
        except (SplineError, ValueError):
            continue
        times = np.linspace(0.0, spline.duration, SPLINE_SAMPLES)
        agents[j].spline = spline.evaluate(times)[0][:, :3]
        agents[j].spline_duration = float(spline.duration)
        keys = [(key, at) for (k, key), at in arrivals.items() if k == j]
        if len(keys) == len(points) - 1:
            marked = [(i + 1, key, at) for i, (key, at) in enumerate(keys) if key in MARKERS]
            agents[j].markers = np.asarray([points[i][:3] for i, _, _ in marked]).reshape(-1, 3)
            agents[j].marker_labels = [f"{key} at t={at:.2f} s" for _, key, at in marked]


def _rekep(planner: Any, agents: list[AgentIntent], agent_names: Sequence[str]) -> str:
    """The baseline's stage text; its subgoal and path polylines into ``agents``."""
    stages, idx = getattr(planner, "stages", []), int(getattr(planner, "idx", 0))
    stage = ""
    if 0 <= idx < len(stages):
        s = stages[idx]
        who = ", ".join(agent_names[a] for a in s.agents if a < len(agent_names))
        stage = f"{s.index}: {s.node} by {who}"
    subgoal = getattr(planner, "subgoal", None)
    traj = getattr(planner, "traj", None)
    if traj is not None:
        for a, line in zip(traj.agents, traj.polylines, strict=False):
            if a < len(agents):
                agents[a].spline = np.asarray(line, float)[:, :3]
    if subgoal is not None and 0 <= idx < len(stages):
        goal = np.asarray(subgoal, float).reshape(-1, 4)
        for row, a in enumerate(stages[idx].agents):
            if a < len(agents) and row < len(goal):
                agents[a].waypoints = goal[row : row + 1, :3]
                agents[a].nodes = [stages[idx].node]
    return stage

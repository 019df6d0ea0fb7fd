"""What the controller carries from one cycle of an episode to the next (Algorithm 1's state).

:class:`EpisodeState` holds ``R``, the assignment and its candidate (warm starts, problem
structure reused while ``R`` and the assignment hold), the grasp offsets, the points waiting
agents hold, the agents turning after a backtrack or a stop, and the previous arrival times
and horizon (warm starts of slots 2 and 3). The stages of a cycle read it and return values;
:meth:`GocMpc.step <goc_framework.mpc.cycle.GocMpc.step>` applies them with the ``apply_*``
commands here, the only code that writes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import TaskGraph
from goc_framework.mpc import progression
from goc_framework.mpc.horizon_stage import Tracked
from goc_framework.mpc.phases import Backtracked, Progressed
from goc_framework.mpc.timing_stage import Timed
from goc_framework.mpc.waypoint_stage import WaypointStage
from goc_framework.planning.agent_rows import RowPlan
from goc_framework.planning.assignment.candidates import Candidate
from goc_framework.planning.observed import KeypointMemory


@dataclass
class EpisodeState:
    """The state of one episode between cycles.

    Attributes:
        remaining: ``R``, the nodes not yet complete.
        assign: The incumbent assignment (subtask -> agent).
        home: ``(M, 4)`` the agents' configurations at the episode's start [m, rad].
        memory: The keypoints last seen (and carried while held).
        offsets: Keypoint -> grasp offset ``r_k = p_k - q_holder`` [m].
        settling: The grasp offsets still settling.
        last_gripper: Agent -> where it last acted with its gripper, until it has risen.
        waiting: Agent -> (the node it waits for, the point where it holds).
        turning: The agents turning after a backtrack or a stop.
        arrivals: ``(agent, key)`` -> arrival time planned in the previous cycle [s].
        cand: The incumbent's candidate (``None`` before the first plan).
        warm: Previous waypoints per ``(agent, node)`` (slot 1's warm start).
        previous_horizon: The previous horizon plan (slot 3's warm start), if it succeeded.
        epoch: How many times ``R`` has changed (a node progressed or came back).
        infeasible_cycles: Cycles in a row without a feasible assignment.
        searched_once: An assignment search has chosen before (later choices are events).
        status: ``"running"``, ``"done"`` or ``"infeasible"``.
        reason: Why the controller gave up, when it did.
    """

    remaining: set[str]
    assign: tuple[int, ...]
    home: np.ndarray
    memory: KeypointMemory
    offsets: dict[str, np.ndarray] = field(default_factory=dict)
    settling: progression.Settling = field(default_factory=dict)
    last_gripper: dict[int, np.ndarray] = field(default_factory=dict)
    waiting: dict[int, tuple[str, np.ndarray]] = field(default_factory=dict)
    turning: set[int] = field(default_factory=set)
    arrivals: dict[tuple[int, str], float] = field(default_factory=dict)
    cand: Candidate | None = None
    warm: dict[tuple[int, str], np.ndarray] = field(default_factory=dict)
    previous_horizon: np.ndarray | None = None
    epoch: int = 0
    infeasible_cycles: int = 0
    searched_once: bool = False
    status: str = "running"
    reason: str = ""

    @classmethod
    def start(cls, task: TaskGraph, obs: Observation) -> EpisodeState:
        """The state before the first cycle: every node remains, subtask ``k`` to ``k mod M``."""
        return cls(
            remaining=set(task.nodes),
            assign=tuple(k % task.num_agents for k in range(len(task.subtasks))),
            home=np.asarray(obs.q, dtype=float).copy(),
            memory=KeypointMemory(task),
        )

    def ordered(self, task: TaskGraph) -> tuple[str, ...]:
        """``R`` in topological order."""
        return tuple(v for v in task.order if v in self.remaining)

    def observe(self, obs: Observation, task: TaskGraph) -> Observation:
        """The observation completed from memory, held keypoints moved with their gripper.

        Unseen keypoints come from :attr:`memory`
        (:meth:`~goc_framework.planning.observed.KeypointMemory.complete`); held ones not
        observed this cycle are carried by the holders of the hold edges out of completed
        nodes (:meth:`~goc_framework.planning.observed.KeypointMemory.carry`); settling
        grasp offsets follow the observed objects (:func:`progression.settle_offsets`).
        """
        obs = self.memory.complete(obs)
        if not (self.memory.fresh >= obs.keypoints.keys() and obs.tool_rotations is None):
            held = progression.holders(task, self.remaining, self.assign)
            obs = self.memory.carry(obs, held, self.offsets)
        progression.settle_offsets(obs, self.offsets, self.settling)
        return obs

    def adopt(self, best: Candidate) -> None:
        """Make ``best`` the incumbent: its assignment, its plan and the next warm start."""
        assert best.solution is not None
        w = best.solution.w
        self.assign, self.cand = best.assign, best
        self.warm = {key: best.problem.waypoint(w, *key).copy() for key in best.problem.index}

    def apply_backtrack(self, back: Backtracked, last_gripper: dict[int, np.ndarray]) -> None:
        """Lines 1-6 done: the sources of violated cut edges are back in ``R``.

        Their agents turn; ``last_gripper`` keeps the agents still rising from their gripper
        node. With ``R`` empty the episode is done.
        """
        self.remaining |= set(back.nodes)
        self.epoch += len(back.nodes)
        self.turning |= set(back.agents)
        self.last_gripper = last_gripper
        if not self.remaining:
            self.status = "done"

    def apply_waypoints(self, stage: WaypointStage) -> None:
        """Lines 7-10 done: adopt the chosen candidate; count or give up infeasible cycles."""
        self.infeasible_cycles = stage.infeasible_cycles
        self.searched_once = stage.searched_once
        self.status, self.reason = stage.status, stage.reason
        if stage.adopt is not None:
            self.adopt(stage.adopt)

    def apply_timing(self, plan: RowPlan, timed: Timed) -> None:
        """Lines 11-12 done: the new waits and turns, the arrivals for the next warm start."""
        self.waiting, self.turning, self.arrivals = plan.waiting, plan.turning, timed.arrivals

    def apply_progress(self, done: Progressed) -> None:
        """Lines 13-20 done: the progressed nodes leave ``R``; agents stopped at them turn."""
        self.remaining -= set(done.nodes)
        self.epoch += len(done.nodes)
        self.turning |= done.stopped
        self.last_gripper.update(done.last_gripper)
        self.offsets.update(done.offsets)
        self.settling.update(done.settling)
        if not self.remaining:
            self.status = "done"

    def apply_horizon(self, tracked: Tracked) -> None:
        """Lines 24-26 done: the horizon plan the next cycle's horizon starts from."""
        self.previous_horizon = tracked.previous

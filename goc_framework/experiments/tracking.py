"""Whether each arm follows its command: the tracking monitor of an episode.

Two signs, each judged over the last ``max_time`` [s] (the world's
:class:`~goc_framework.interfaces.world.TrackingLimits`):

- **off its path:** each observation at ``t'`` is compared with the command sent ``L``
  earlier (``L`` = ``lookahead``, sent at ``t = t' - L``), whose samples say where the
  gripper should be by now: ``p_hat_j = interp(t' - t, [0, dt, 2 dt, ...], [p_j(t), P_1j,
  P_2j, ...])``, ``P_kj`` the command's ``k``-th sample of agent ``j``. The error
  ``e_j = |p_j(t') - p_hat_j|`` [m] above ``max_error`` in at least ``fraction`` of the
  window's checks is a fault (an arm swinging about its path, a controller that cannot
  follow).
- **stalled:** each step's commanded displacement ``c_j`` (where the command put the
  gripper one step on, minus where it was) against the achieved one ``d_j``: with
  ``C_j = sum c_j`` and ``D_j = sum d_j`` over the window, ``rho_j = D_j . C_j / |C_j|^2``
  is the share of the commanded travel made good. ``rho_j < min_progress`` while
  ``|C_j| >= min_travel`` [m] is a fault (an arm held by an obstacle or a joint limit; a
  planner that re-plans from the measured state commands a stalled arm only a little
  motion per step, so the first sign misses it; commands that dither about a point add up
  to no travel and are not judged).

A fault is one :class:`~goc_framework.interfaces.events.TrackingFault`; it ends when a
window has no check off the path and the arm made good at least :data:`RECOVERED` of its
commanded travel (at least half ``min_travel``), or was hardly commanded to move (less
than a quarter of it); a later one is a new fault.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from goc_framework.interfaces.events import TrackingFault
from goc_framework.interfaces.world import Command, Observation, TrackingLimits


def expected_positions(before: Observation, command: Command, t_next: float) -> np.ndarray:
    """Where ``command`` puts each gripper at ``t_next`` [s]: ``(M, 3)`` [m].

    Linear between the samples, from the positions at ``before.t``; held at the last sample
    after the command's end.
    """
    pos = np.asarray(command.positions, float)[:, :, :3]
    start = np.asarray(before.q, float)[None, :, :3]
    samples = np.concatenate([start, pos], axis=0)
    times = float(command.dt) * np.arange(samples.shape[0])
    lag = float(np.clip(t_next - before.t, 0.0, times[-1]))
    k = min(int(np.searchsorted(times, lag, side="right")) - 1, samples.shape[0] - 2)
    if k < 0:
        return samples[0].copy()
    w = (lag - times[k]) / (times[k + 1] - times[k])
    return (1.0 - w) * samples[k] + w * samples[k + 1]


RECOVERED = 0.5
"""A stalled arm's fault ends once it makes good this share of its commanded travel over a
window (and no check is off its path): an arm creeping at about the stall threshold is one
fault, not one every few steps."""


@dataclass
class _Check:
    """One step's evidence, per agent."""

    t: float
    off: np.ndarray
    error: np.ndarray
    commanded: np.ndarray
    achieved: np.ndarray
    """``(M, 3)`` displacements in the step [m]: the command's and the arm's."""


@dataclass
class TrackingMonitor:
    """Declares tracking faults from consecutive observations (see the module docstring).

    Attributes:
        limits: The world's :class:`~goc_framework.interfaces.world.TrackingLimits`.
        num_agents: Agents monitored.
        faults: Every fault declared so far.
        max_error: Largest path error ``e_j`` seen per agent [m].
    """

    limits: TrackingLimits
    num_agents: int
    faults: list[TrackingFault] = field(default_factory=list)
    max_error: np.ndarray = field(init=False)
    _sent: deque[tuple[Observation, Command]] = field(init=False)
    _window: deque[_Check] = field(init=False)
    _started: float | None = field(init=False)
    _declared: list[bool] = field(init=False)

    def __post_init__(self) -> None:
        self.max_error = np.zeros(self.num_agents)
        self._sent = deque()
        self._window = deque()
        self._started = None
        self._declared = [False] * self.num_agents

    def update(
        self, before: Observation, command: Command, after: Observation
    ) -> list[TrackingFault]:
        """Check one step; returns the faults declared by it (at most one per agent).

        ``command`` was sent at ``before``; ``after`` is what the world returned.
        """
        if np.asarray(command.positions).shape[0] == 0:
            return []
        now = np.asarray(after.q, float)[:, :3]
        start = np.asarray(before.q, float)[:, :3]
        commanded = expected_positions(before, command, after.t) - start
        achieved = now - start
        self._sent.append((before, command))
        due = after.t - self.limits.lookahead + 1e-9
        while len(self._sent) > 1 and self._sent[1][0].t <= due:
            self._sent.popleft()
        error = np.zeros(self.num_agents)
        if self._sent[0][0].t <= due:
            sent_at, sent = self._sent[0]
            error = np.linalg.norm(now - expected_positions(sent_at, sent, after.t), axis=1)
            self.max_error = np.maximum(self.max_error, error)
        off = error > self.limits.max_error
        return self._declare(_Check(after.t, off, error, commanded, achieved))

    def _declare(self, check: _Check) -> list[TrackingFault]:
        """Add one check; a fault where the last window shows either sign."""
        lim = self.limits
        self._started = check.t if self._started is None else self._started
        self._window.append(check)
        while self._window and self._window[0].t < check.t - lim.max_time - 1e-9:
            self._window.popleft()
        if check.t - self._started < lim.max_time - 1e-9:
            return []
        off = np.mean([c.off for c in self._window], axis=0)
        wanted = np.sum([c.commanded for c in self._window], axis=0)  # (M, 3)
        made = np.sum([c.achieved for c in self._window], axis=0)
        travel = np.linalg.norm(wanted, axis=1)
        along = np.einsum("ij,ij->i", made, wanted)
        progress = np.divide(along, travel**2, out=np.ones_like(travel), where=travel > 0)
        stalled = (travel >= lim.min_travel) & (progress < lim.min_progress)
        new: list[TrackingFault] = []
        for j in range(self.num_agents):
            faulty = bool(off[j] >= lim.fraction or stalled[j])
            idle = travel[j] < 0.25 * lim.min_travel  # hardly commanded to move at all
            moving = idle or (travel[j] >= 0.5 * lim.min_travel and progress[j] >= RECOVERED)
            if off[j] == 0.0 and moving:
                self._declared[j] = False
            if faulty and not self._declared[j]:
                self._declared[j] = True
                since = next((c.t for c in self._window if c.off[j]), self._window[0].t)
                worst = max(float(c.error[j]) for c in self._window)
                new.append(
                    TrackingFault(
                        agent=j,
                        error=worst,
                        progress=float(progress[j]),
                        since=float(since),
                        t=check.t,
                    )
                )
        self.faults.extend(new)
        return new

    def describe(self, names: list[str]) -> str:
        """The faults in words, for a failed episode's reason (``""`` when none)."""
        if not self.faults:
            return ""
        first = self.faults[0]
        more = f" (and {len(self.faults) - 1} more)" if len(self.faults) > 1 else ""
        lim = self.limits
        return (
            f"the arm of agent {names[first.agent]!r} did not follow its command in the "
            f"{lim.max_time:g} s to t={first.t:.2f} s: it made good {first.progress:.0%} of the "
            f"commanded travel and was up to {first.error:.3f} m off its path{more}"
        )

"""The three solver slots of a GoC-MPC cycle: what a backend is given and returns.

A backend implements one slot: it takes a *built* problem (a pure value from
:mod:`goc_framework.planning.problems`) and returns a solution (its type is defined beside the
problem and re-exported here). Backends may keep native solver objects between calls and update
them in place while the problem's structure (its ``structure_key``) is unchanged. A backend never
raises on a numerical failure: it returns ``success=False`` and the cycle keeps its previous
plan.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from goc_framework.planning.problems.horizon import HorizonProblem, HorizonSolution
from goc_framework.planning.problems.timing import TimingProblem, TimingSolution
from goc_framework.planning.problems.waypoint import WaypointProblem, WaypointSolution

__all__ = [
    "HorizonSolution",
    "HorizonSolver",
    "TimingSolution",
    "TimingSolver",
    "WaypointSolution",
    "WaypointSolver",
]


class WaypointSolver(ABC):
    """Slot 1: waypoints ``W`` for a fixed assignment (the assignment search calls it)."""

    name: str = ""

    @abstractmethod
    def solve(self, problem: WaypointProblem, w0: np.ndarray) -> WaypointSolution:
        """Solve from the initial guess ``w0``."""

    def solve_until(
        self, problem: WaypointProblem, w0: np.ndarray, deadline: float
    ) -> WaypointSolution:
        """Solve from ``w0``, stopping early once the thread's CPU time passes ``deadline``.

        The anytime assignment search solves its candidates this way within the cycle
        budget: a solution stopped early has ``finished=False`` and its ``w`` (the last
        iterate) is the start the search resumes from in a later cycle. A backend that
        stops between iterations checks ``time.thread_time() >= deadline`` after each one
        and always runs at least one. This default cannot stop early and solves to the end.

        ``deadline`` is a reading of the planner's CPU clock
        (:class:`~goc_framework.interfaces.planner.Clocks`), ``time.thread_time()`` unless
        the planner was given other clocks (a test's virtual ones, whose fake backends
        compare with the same clock).

        Args:
            problem: The built waypoint problem.
            w0: Initial guess.
            deadline: A reading of the planner's CPU clock [s].
        """
        del deadline
        return self.solve(problem, w0)


class TimingSolver(ABC):
    """Slot 2: time deltas and waypoint velocities of every agent's spline."""

    name: str = ""

    @abstractmethod
    def solve(self, problem: TimingProblem) -> TimingSolution:
        """Solve; ``problem.tau_init`` is the warm start when given."""


class HorizonSolver(ABC):
    """Slot 3: the short receding-horizon tracking QP."""

    name: str = ""

    @abstractmethod
    def solve(self, problem: HorizonProblem) -> HorizonSolution:
        """Solve; backends may warm-start from their previous solution."""

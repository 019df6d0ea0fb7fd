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
from dataclasses import dataclass

import numpy as np

from goc_framework.planning.problems.horizon import HorizonProblem, HorizonSolution
from goc_framework.planning.problems.timing import TimingProblem, TimingSolution
from goc_framework.planning.problems.waypoint import WaypointProblem, WaypointSolution

__all__ = [
    "HorizonSolution",
    "HorizonSolver",
    "SolveLimits",
    "TimingSolution",
    "TimingSolver",
    "WaypointSolution",
    "WaypointSolver",
]


@dataclass(frozen=True)
class SolveLimits:
    """How far one waypoint solve may go (:meth:`WaypointSolver.solve_within`).

    ``None`` everywhere is the backend's own unbounded solve (:meth:`WaypointSolver.solve`).

    Attributes:
        deadline: Stop once the thread's CPU clock passes this reading [s]
            (:meth:`WaypointSolver.solve_until`); ``None``: no deadline.
        max_iter: Stop after at most this many iterations (a backend's own limit still
            applies when it is lower); the solution is ``finished`` and its ``success`` says
            whether the last iterate is feasible. ``None``: the backend's limit.
        elastic_limit: Declare the problem locally infeasible (``success=False``,
            ``finished=True``) after this many iterations in a row whose linearisation had
            no feasible step, instead of raising the penalty to its end. ``None``: the
            backend's own rule.
    """

    deadline: float | None = None
    max_iter: int | None = None
    elastic_limit: int | None = None

    @property
    def unbounded(self) -> bool:
        """Whether no limit is set."""
        return self.deadline is None and self.max_iter is None and self.elastic_limit is None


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

    def solve_within(
        self, problem: WaypointProblem, w0: np.ndarray, limits: SolveLimits
    ) -> WaypointSolution:
        """Solve from ``w0`` within ``limits`` (an iteration cap, an early infeasible exit).

        The planner bounds its solves this way when it has a cycle budget: the incumbent's
        warm re-solve gets an iteration cap, the assignment search's candidates an early
        exit when they cannot be made feasible. This default honours only the deadline
        (:meth:`solve_until`); a backend that iterates overrides it.

        Args:
            problem: The built waypoint problem.
            w0: Initial guess.
            limits: The bounds of this solve.
        """
        if limits.deadline is not None:
            return self.solve_until(problem, w0, limits.deadline)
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

"""The three solver slots of a GoC-MPC cycle and their solution types.

A backend implements one slot: it takes a *built* problem (a pure value from
:mod:`goc_framework.problems`) and returns a solution. Backends may keep native solver
objects between calls and update them in place while the problem's structure (its
``structure_key``) is unchanged. A backend never raises on a numerical failure: it returns
``success=False`` and the cycle keeps its previous plan.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from goc_framework.problems.horizon import HorizonProblem
    from goc_framework.problems.timing import TimingProblem
    from goc_framework.problems.waypoint import WaypointProblem


@dataclass
class WaypointSolution:
    """Result of the waypoint subproblem for one assignment.

    Attributes:
        success: Whether a feasible point was found (max violation <= the solver's tolerance).
        w: Decision vector (see :class:`~goc_framework.problems.waypoint.WaypointProblem`).
        objective: Surrogate objective at ``w`` [m].
        violation: Max constraint violation at ``w``.
        iterations: Solver iterations.
        info: Backend-specific extras.
    """

    success: bool
    w: np.ndarray
    objective: float
    violation: float
    iterations: int = 0
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class TimingSolution:
    """Result of the timing subproblem.

    Attributes:
        success: Whether the solve converged to a feasible point.
        taus: Per agent, time deltas ``Delta_j`` of shape ``(N_j,)`` [s].
        velocities: Per agent, waypoint velocities ``V_j`` of shape ``(N_j + 1, d)``
            (row 0 = current velocity, last row = 0) [m/s, rad/s].
        objective: ``sum tau + w_a * acceleration cost``.
        iterations: Outer iterations.
        info: Backend-specific extras.
    """

    success: bool
    taus: list[np.ndarray]
    velocities: list[np.ndarray]
    objective: float
    iterations: int = 0
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class HorizonSolution:
    """Result of the short-horizon QP.

    Attributes:
        success: Whether the QP solved.
        positions: ``(H, M, d)`` configurations at ``t + k dt``, ``k = 1..H``.
        velocities: ``(H, M, d)`` velocities at the same instants.
        objective: QP objective.
        info: Backend-specific extras.
    """

    success: bool
    positions: np.ndarray
    velocities: np.ndarray
    objective: float = float("nan")
    info: dict[str, Any] = field(default_factory=dict)


class WaypointSolver(ABC):
    """Slot 1: waypoints ``W`` for a fixed assignment (the assignment search calls it)."""

    name: str = ""

    @abstractmethod
    def solve(self, problem: WaypointProblem, w0: np.ndarray) -> WaypointSolution:
        """Solve from the initial guess ``w0``."""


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

"""What the assignment search may do in what is left of one cycle's CPU budget.

A search step of kind ``k`` fits when ``c + e_k + e_rest <= B``: ``c`` the CPU time the
cycle has used so far, ``e`` the :class:`~goc_framework.planning.assignment.search.StepCosts`
estimates of the step and of the timing and horizon solves still to come (``rest``), ``B``
the budget [s]. A candidate's solve stops at ``cpu0 + B - e_rest`` [s, a reading of the CPU
clock; ``cpu0`` when the cycle began], so that a solve admitted on its estimate that runs
longer (one whose NLP cannot be satisfied runs every iteration) stops at the budget's end
and resumes in a later cycle.
"""

from __future__ import annotations

from goc_framework.planning.assignment.search import Clock, SearchJob, StepCosts


class CpuBudget:
    """One cycle's CPU budget for the assignment search: :meth:`allow` and :meth:`deadline`.

    Without a budget every step fits and no solve stops; so while ``planless`` (a job whose
    agents have no feasible plan) has found none. A ``starved`` job (no step for many
    cycles) gets its first step regardless, solved to its end.

    Args:
        budget: ``B`` [s], or ``None`` for no budget.
        costs: The step estimates ``e``.
        cpu0: The CPU clock's reading when the cycle began [s].
        cpu: The CPU clock [s].
        starved: The job has had no step for too long: its first step is free.
        planless: The job to work on until it has a feasible plan, if any.
    """

    def __init__(
        self,
        budget: float | None,
        costs: StepCosts,
        cpu0: float,
        cpu: Clock,
        starved: bool = False,
        planless: SearchJob | None = None,
    ) -> None:
        self.budget = budget
        self.costs = costs
        self.cpu0 = cpu0
        self.cpu = cpu
        self.planless = planless
        self.free = starved
        """The next step fits regardless (a starved job's first)."""
        self.unbounded = budget is None
        """The step last allowed runs without a deadline."""

    def allow(self, kind: str) -> bool:
        """Whether a step of ``kind`` fits what is left: ``c + e_kind + e_rest <= B``."""
        if self.budget is None or (
            self.planless is not None and self.planless.provisional() is None
        ):
            self.unbounded = True
            return True
        self.unbounded = self.free
        if self.free:
            self.free = False
            return True
        used = self.cpu() - self.cpu0
        return used + self.costs.estimate(kind) + self.costs.estimate("rest") <= self.budget

    def deadline(self) -> float | None:
        """When the solve of the step last allowed stops: ``cpu0 + B - e_rest`` [s].

        ``None`` when it runs to its end (no budget, a planless or starved job).
        """
        if self.unbounded or self.budget is None:
            return None
        return self.cpu0 + self.budget - self.costs.estimate("rest")

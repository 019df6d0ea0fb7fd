"""When the assignment search works, and how much (Algorithm 1, lines 7-10, slot 1).

The incumbent assignment's problem is solved every cycle: built anew after an event (``R``
changed) and at the periodic re-search every ``reassign_period`` cycles, refreshed in place
and re-solved warm in between (with a budget, the warm re-solve stops after
:data:`RESOLVE_MAX_ITER` iterations; a failed iterate keeps the previous plan). Those cycles
start an assignment search (:class:`~goc_framework.planning.assignment.search.SearchJob`).

In-thread (``planner.search_workers=0``), the search works within the cycle's CPU budget
(:class:`~goc_framework.planning.assignment.budget.CpuBudget`) and goes on in the next
cycles until it is done (an event meanwhile starts the next search once it is); its choice
replaces the incumbent when it is better. While the incumbent has no feasible plan the
search works past the budget until it has one (the greedy assignment of its cost model,
solved first; without a budget it runs to its end).

With a worker (:class:`~goc_framework.mpc.search_worker.SearchWorker`), the search runs in
the worker process and the control thread solves only the incumbent. When the worker's
choice comes back, the cycle builds it on its own data and solves it warm from the
worker's waypoints in place of the incumbent's re-solve (the incumbent keeps its previous
plan for that cycle), and adopts it when it beats the incumbent by the hysteresis there.
The first cycle of an ``R`` without a feasible incumbent plan restarts the worker with an
urgent search (the greedy assignment first, its first feasible candidate sent back at once);
the cycles follow the previous plan meanwhile, and only when there has never been a plan
does the in-thread search work past the budget until it has one. A worker that dies is
replaced and its search started again.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from goc_framework.errors import GocError
from goc_framework.mpc.search_worker import SearchReply, SearchWorker, WorkerLostError
from goc_framework.planning.assignment.budget import CpuBudget
from goc_framework.planning.assignment.candidates import (
    Candidate,
    SearchOptions,
    WaypointContext,
    candidate,
    keep_locked,
    select,
    solve_candidate,
)
from goc_framework.planning.assignment.search import STEP_KINDS, Clock, SearchJob, StepCosts
from goc_framework.planning.slots import SolveLimits, WaypointSolver

STARVED_CYCLES = 10
"""After this many cycles without a search step, one step runs whatever the budget says:
where the cycle's own solves fill the budget (large teams on a slow or loaded machine), the
search still goes on, one step every this many cycles."""

RESOLVE_MAX_ITER = 10
"""With a budget, the incumbent's warm re-solve stops after this many SQP iterations (a warm
re-solve converges in a few; one that does not is cut here and, when its last iterate is
infeasible, the previous plan is kept)."""
ELASTIC_LIMIT = 8
"""With a budget, a candidate's solve gives up after this many iterations in a row without
a feasible linearised step (instead of raising the elastic penalty to its end: such
candidates are rejected anyway, and each further elastic QP costs a whole solve)."""
CANDIDATE_LIMITS = SolveLimits(elastic_limit=ELASTIC_LIMIT)
"""The bounds of a search candidate's solve with a budget (in the cycles or in the worker),
of the first plan's and of the fallback solved when nothing is feasible, besides a search
step's deadline."""
INCUMBENT_LIMITS = SolveLimits(max_iter=RESOLVE_MAX_ITER)
"""The bounds of the incumbent's warm re-solve with a budget."""

MAX_WORKER_LOSSES = 3
"""After this many lost search workers in an episode the search runs in the cycles."""

Warm = Mapping[tuple[int, str], np.ndarray]
"""Previous waypoints per ``(agent, node)`` [m, rad]."""

SearchHook = Callable[[WaypointContext, tuple[int, ...], Warm, Candidate | None], None]
"""``hook(ctx, incumbent, warm, chosen)`` after an assignment search."""

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Incumbent:
    """What the schedule reads of the episode's state.

    Attributes:
        assign: The incumbent assignment.
        cand: Its candidate of an earlier cycle (``None`` before the first plan).
        warm: Previous waypoints per ``(agent, node)``.
        epoch: How many times ``R`` has changed so far.
    """

    assign: tuple[int, ...]
    cand: Candidate | None
    warm: Warm
    epoch: int


@dataclass(frozen=True)
class Planned:
    """Slot 1's choice in one cycle.

    Attributes:
        best: The candidate to follow (``None``: no feasible plan this cycle).
        solves: Waypoint NLP solves in the cycle.
    """

    best: Candidate | None
    solves: int


class SearchSchedule:
    """The assignment search of one episode, scheduled across cycles: :meth:`plan`.

    Args:
        solver: Slot 1 backend.
        options: Search settings.
        budget: ``B``, the CPU budget of a cycle [s] (``None``: searches run to their end).
        reassign_period: A search starts at least every this many cycles.
        cpu: The CPU clock [s].
        costs: The step estimates (those the first plan taught).
        searched_epoch: The ``R`` epoch the last search was made for (``-1``: none yet).
        worker: The worker process the searches run in (``None``: in-thread); the schedule
            owns it from here and stops it in :meth:`close`.
    """

    def __init__(
        self,
        solver: WaypointSolver,
        options: SearchOptions,
        budget: float | None,
        reassign_period: int,
        cpu: Clock,
        costs: StepCosts,
        searched_epoch: int = -1,
        worker: SearchWorker | None = None,
    ) -> None:
        self.solver, self.options, self.budget = solver, options, budget
        self.reassign_period, self.cpu, self.costs = reassign_period, cpu, costs
        self.job: SearchJob | None = None
        """The search at work, if any."""
        self.searched_epoch = searched_epoch
        """The ``R`` epoch the last search started on; a later epoch starts the next one."""
        self.failed = False
        """A cycle since the last search started had no feasible plan: start the next."""
        self.cycles_since_search = 0
        self.warned_starved = False
        self.worker = worker
        """The search worker, if any."""
        self.worker_losses = 0
        """Workers lost so far."""
        self.urgent = -1
        """The last ``R`` epoch whose lack of a feasible plan restarted the worker."""
        bounded = budget is not None
        self.candidate_limits = CANDIDATE_LIMITS if bounded else None
        self.incumbent_limits = INCUMBENT_LIMITS if bounded else None

    def close(self) -> None:
        """Stop the search worker, if any (the episode is over)."""
        if self.worker is not None:
            self.worker.close()
            self.worker = None

    def plan(
        self, ctx: WaypointContext, inc: Incumbent, cpu0: float, on_search: SearchHook | None
    ) -> Planned:
        """Lines 7-10: the incumbent solved, the search worked on; the candidate to follow.

        Args:
            ctx: This cycle's problem data.
            inc: The incumbent.
            cpu0: The CPU clock's reading when the cycle began [s].
            on_search: Called when a search finishes.
        """
        self.cycles_since_search += 1
        if self.worker is not None and self.job is None:
            return self._worker_cycle(ctx, inc, cpu0, on_search)
        # an event while a search works does not throw its work away: the search goes on
        # (on the new R, see SearchJob._candidate) and the next one starts when it is done
        need = self.failed or inc.epoch != self.searched_epoch
        if self.job is None and (need or self.cycles_since_search >= self.reassign_period):
            self.job = self._job(ctx, inc)
            self.searched_epoch, self.failed, self.cycles_since_search = inc.epoch, False, 0
            main = self._built(ctx, inc)
        else:
            main = self._refreshed(ctx, inc)
            main = self._built(ctx, inc) if main is None else self._resolved(main, inc.warm)
        solves = int(main is not None)
        feasible = main is not None and bool(np.isfinite(main.cost))
        best = main if feasible else None
        if self.job is not None:
            found, n = self._work(ctx, main, inc, not feasible, cpu0, on_search)
            best, solves = found or best, solves + n
        self.failed = self.failed or best is None
        return Planned(best, solves)

    def _job(self, ctx: WaypointContext, inc: Incumbent) -> SearchJob:
        """A new in-thread search from this cycle."""
        return SearchJob(
            ctx,
            inc.assign,
            self.options,
            self.solver,
            warm_by_node=self.budget is not None,
            limits=self.candidate_limits,
        )

    def _worker_cycle(
        self, ctx: WaypointContext, inc: Incumbent, cpu0: float, on_search: SearchHook | None
    ) -> Planned:
        """:meth:`plan` with the search in the worker (see the module)."""
        planned = self._plan_with_worker(ctx, inc)
        if planned.best is not None:
            return planned
        if self.urgent != inc.epoch:  # the worker starts again, greedy first
            self.urgent, self.searched_epoch, self.cycles_since_search = inc.epoch, inc.epoch, 0
            self._send(lambda w: w.start(ctx, inc.assign, dict(inc.warm), inc.epoch, True))
        if inc.cand is not None:
            return planned  # the stage follows the previous plan, or the incumbent's
        # no plan ever (the first plan failed): the in-thread search works past the budget
        # until it has one
        self.failed = False
        self.job = self._job(ctx, inc)
        found, n = self._work(ctx, None, inc, True, cpu0, on_search)
        self.failed = found is None
        return Planned(found, planned.solves + n)

    def _plan_with_worker(self, ctx: WaypointContext, inc: Incumbent) -> Planned:
        """Lines 7-10 with the search in the worker: the incumbent, or the worker's choice."""
        worker = self.worker
        assert worker is not None
        need = self.failed or inc.epoch != self.searched_epoch
        starting = not worker.busy and (need or self.cycles_since_search >= self.reassign_period)
        if starting:  # (a lost worker sets failed again: the next cycle starts anew)
            self.searched_epoch, self.failed, self.cycles_since_search = inc.epoch, False, 0
            self._send(lambda w: w.start(ctx, inc.assign, dict(inc.warm), inc.epoch))
        elif worker.busy and inc.epoch != worker.epoch:
            self._send(lambda w: w.update(ctx, inc.assign, dict(inc.warm), inc.epoch))
        main = self._refreshed(ctx, inc)
        fresh = main is None
        if fresh:
            main = self._built(ctx, inc)
        reply = None if fresh else self._poll()
        challenger = None if reply is None else self._challenger(ctx, reply, inc)
        if challenger is not None and main is not None:
            pair = [c for c in (main, challenger) if np.isfinite(c.cost)]
            best = select(pair, inc.assign, self.options)
            return Planned(best, 1)
        if main is not None and not fresh:
            main = self._resolved(main, inc.warm)
        solves = int(main is not None)
        feasible = main is not None and bool(np.isfinite(main.cost))
        self.failed = self.failed or not feasible
        return Planned(main if feasible else None, solves)

    def _send(self, what: Callable[[SearchWorker], None]) -> None:
        """Send the worker a message; a lost worker is replaced (the search starts again)."""
        if self.worker is None:
            return
        try:
            what(self.worker)
        except WorkerLostError as exc:
            self._replace_worker(exc)

    def _poll(self) -> SearchReply | None:
        """The worker's reply, if one came; a lost worker is replaced."""
        if self.worker is None:
            return None
        try:
            reply = self.worker.poll()
        except WorkerLostError as exc:
            self._replace_worker(exc)
            return None
        return reply

    def _replace_worker(self, exc: WorkerLostError) -> None:
        """Start a new worker in place of a lost one; the next cycle starts a search.

        After :data:`MAX_WORKER_LOSSES` losses in an episode, or when a new worker cannot
        start, the searches run in the cycles from then on.
        """
        assert self.worker is not None
        self.worker.close()
        self.worker, self.failed = None, True
        self.worker_losses += 1
        if self.worker_losses >= MAX_WORKER_LOSSES:
            log.warning("%s; the search runs in the cycles from now on", exc)
            return
        log.warning("%s; starting a new search worker", exc)
        try:
            self.worker = SearchWorker(self.solver, self.options, CANDIDATE_LIMITS)
        except GocError as err:
            log.warning("%s; the search runs in the cycles from now on", err)

    def _challenger(
        self, ctx: WaypointContext, reply: SearchReply, inc: Incumbent
    ) -> Candidate | None:
        """The worker's choice built on this cycle's data and solved warm from its waypoints.

        ``None`` when it is the incumbent, has no feasible assignment, was chosen for another
        ``R`` (an event since; the next search starts), or has no hold order now.
        """
        if reply.assign is None or reply.remaining != ctx.remaining:
            return None
        assign = keep_locked(ctx.task, ctx.remaining, reply.assign, inc.assign)
        if assign == inc.assign:
            return None
        cand = candidate(ctx, assign)
        if cand is None:
            return None
        warm = {**inc.warm, **reply.warm}
        return solve_candidate(cand, self.solver, warm, by_node=True, limits=self.incumbent_limits)

    def _built(self, ctx: WaypointContext, inc: Incumbent) -> Candidate | None:
        """The incumbent's candidate built from ``ctx`` and solved warm.

        ``None`` when the assignment has no hold order. Its build time teaches the budget
        what a search step that builds costs (its warm solve is no guide to a candidate's).
        """
        t0 = self.cpu()
        main = candidate(ctx, inc.assign)
        t1 = self.cpu()
        if main is None:
            return None
        solve_candidate(main, self.solver, inc.warm)
        self.costs.record("build", t1 - t0)
        return main

    def _resolved(self, main: Candidate, warm: Warm) -> Candidate:
        """``main`` re-solved warm; a failed iterate does not replace its previous plan."""
        kept = main.solution  # the previous plan, when main is the kept candidate
        solve_candidate(main, self.solver, warm, limits=self.incumbent_limits)
        if not np.isfinite(main.cost):
            main.solution = kept
            main = Candidate(main.assign, main.actors, main.paths, main.problem, main.remaining)
        return main

    @staticmethod
    def _refreshed(ctx: WaypointContext, inc: Incumbent) -> Candidate | None:
        """The previous cycle's candidate, refreshed in place, when its structure still holds.

        The structure (``R``, the assignment, the grasp offsets) changes only at events,
        which start a search; in between only ``q0`` and the keypoints change.
        """
        cand = inc.cand
        if cand is None or cand.assign != inc.assign or cand.remaining != ctx.remaining:
            return None
        cand.problem.refresh(ctx.q0, ctx.keypoints)
        return cand

    def _work(
        self,
        ctx: WaypointContext,
        main: Candidate | None,
        inc: Incumbent,
        need_plan: bool,
        cpu0: float,
        on_search: SearchHook | None,
    ) -> tuple[Candidate | None, int]:
        """Work on the search within what is left of the budget.

        Args:
            ctx: This cycle's problem data.
            main: The incumbent's candidate solved this cycle.
            inc: The incumbent.
            need_plan: ``main`` has no feasible plan: work until there is one.
            cpu0: The CPU clock's reading when the cycle began [s].
            on_search: Called when the search finishes.

        Returns:
            The search's choice when it finishes in this cycle, else, with ``need_plan``,
            its best feasible candidate so far (``None`` if none); and its solves.
        """
        job = self.job
        assert job is not None
        job.update(ctx, main, inc.warm, built_now=self.cycles_since_search == 0)
        job.wants_plan = need_plan and self.budget is not None
        starved = job.cycles_idle >= STARVED_CYCLES
        if starved:
            self._warn_starved(job.cycles_idle)
        planless = job if need_plan else None
        budget = CpuBudget(self.budget, self.costs, cpu0, self.cpu, starved, planless)
        job.run(budget.allow, self.costs, budget.deadline, self.cpu)
        if not job.done:
            return (job.provisional() if need_plan else None), job.solves
        self.job = None
        if on_search is not None:
            on_search(ctx, inc.assign, inc.warm, job.result)
        return job.result, job.solves

    def _warn_starved(self, idle: int) -> None:
        """Say once that the budget leaves no room for a search step."""
        if self.warned_starved:
            return
        self.warned_starved = True
        log.warning(
            "the assignment search had no step for %d cycles: planner.cycle_budget=%s s "
            "leaves no room for one (steps cost about %s); one step runs every %d cycles",
            idle,
            self.budget,
            {k: round(self.costs.estimate(k), 4) for k in STEP_KINDS},
            STARVED_CYCLES,
        )

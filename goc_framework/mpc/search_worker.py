"""The assignment search in a worker process (``planner.search_workers``).

With a cycle budget the control thread's cycles leave the search only what their own solves
do not use; on a machine with a second core the search runs in a worker process instead
(the GIL rules out threads for this work). The control thread solves only the incumbent:

1. :meth:`SearchWorker.start` sends the data of the cycle that starts a search
   (:class:`SearchRequest`); the worker solves the incumbent on them and runs a
   :class:`~goc_framework.planning.assignment.search.SearchJob` to its end.
2. An event while the worker searches (``R`` changed) sends the new data
   (:meth:`SearchWorker.update`, a :class:`DataUpdate`); the job goes on with them between
   two of its steps, as it does in-thread.
3. The worker sends its choice back (:class:`SearchReply`: the assignment and its
   waypoints); :meth:`SearchWorker.poll` never waits for it. The control thread re-checks
   the choice on its current data before adopting it (see
   :mod:`~goc_framework.mpc.search_schedule`).

The worker is a fresh interpreter (not a fork of the control process, whose other threads
may hold locks, nor a re-run of its main script as multiprocessing's spawn does), in a
session of its own, so a Ctrl-C in a terminal reaches only the control process, which stops
the worker from its ``finally`` (:meth:`SearchWorker.close`; one that does not stop within
:data:`JOIN_TIMEOUT_S` is killed). It ignores ``SIGINT`` besides, and exits when the pipe to
it closes (its parent died).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import pickle
import signal
import subprocess
import sys
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from goc_framework.errors import GocError
from goc_framework.model.graph import TaskGraph
from goc_framework.planning.assignment.candidates import (
    Candidate,
    SearchOptions,
    WaypointContext,
    candidate,
    score,
    solve_candidate,
)
from goc_framework.planning.assignment.search import SearchJob
from goc_framework.planning.problems.waypoint import WaypointOptions
from goc_framework.planning.slots import SolveLimits, WaypointSolver

log = logging.getLogger(__name__)

Warm = dict[tuple[int, str], np.ndarray]
"""Waypoints per ``(agent, node)`` [m, rad]."""

_BOOT = "import sys; from goc_framework.mpc.search_worker import main; main(int(sys.argv[1]))"
"""The worker process's program, run by a fresh interpreter (see the module)."""

STOP = "stop"
"""The message that ends a worker."""
JOIN_TIMEOUT_S = 2.0
"""How long :meth:`SearchWorker.close` waits for a worker to stop before terminating it [s]."""


class WorkerLostError(GocError):
    """The search worker died or its pipe broke (the caller restarts the search)."""


@dataclass(frozen=True)
class CycleData:
    """A cycle's waypoint data without the task (sent once, :class:`TaskMessage`).

    Attributes: those of :class:`~goc_framework.planning.assignment.candidates.WaypointContext`
    but ``task``.
    """

    remaining: tuple[str, ...]
    q0: np.ndarray
    keypoints: Mapping[str, np.ndarray]
    offsets: Mapping[str, np.ndarray]
    options: WaypointOptions

    @staticmethod
    def of(ctx: WaypointContext) -> CycleData:
        """``ctx`` without its task (plain dicts: a perception source's mapping may not pickle)."""
        return CycleData(
            tuple(ctx.remaining), ctx.q0, dict(ctx.keypoints), dict(ctx.offsets), ctx.options
        )

    def on(self, task: TaskGraph) -> WaypointContext:
        """The context of these data on ``task``."""
        return WaypointContext(
            task, self.remaining, self.q0, self.keypoints, self.offsets, self.options
        )


@dataclass(frozen=True)
class TaskMessage:
    """The (planning) task the next requests are about; sent before the first of them."""

    task: TaskGraph


@dataclass(frozen=True)
class SearchRequest:
    """Start a search on one cycle's data.

    Attributes:
        job: The search's number (replies and updates carry it).
        data: The data of the cycle that starts the search.
        incumbent: The current assignment.
        warm: Previous waypoints per ``(agent, node)``.
        urgent: The incumbent has no feasible plan: the cost model's greedy assignment is
            solved first and the first feasible candidate is sent at once (a reply with
            ``final=False``), before the search goes on to its end.
    """

    job: int
    data: CycleData
    incumbent: tuple[int, ...]
    warm: Warm
    urgent: bool = False


@dataclass(frozen=True)
class DataUpdate:
    """New data for a search at work (an event changed ``R``); fields as in the request."""

    job: int
    data: CycleData
    incumbent: tuple[int, ...]
    warm: Warm


@dataclass(frozen=True)
class SearchReply:
    """A search's choice.

    Attributes:
        job: The search's number.
        assign: The chosen assignment (``None``: no feasible one).
        remaining: ``R`` of the data it was chosen on.
        warm: Its waypoints per ``(agent, node)`` [m, rad].
        score: Its score on those data.
        solves: Waypoint NLP solves the search made (so far).
        final: The search's choice (``False``: an urgent search's first feasible
            candidate; the choice follows).
    """

    job: int
    assign: tuple[int, ...] | None
    remaining: tuple[str, ...]
    warm: Warm
    score: float
    solves: int
    final: bool = True


def waypoints_of(cand: Candidate) -> Warm:
    """A solved candidate's waypoints per ``(agent, node)`` [m, rad]."""
    if cand.solution is None:
        return {}
    w = cand.solution.w
    return {key: w[s : s + 4].copy() for key, s in cand.problem.index.items()}


class SearchWorker:
    """One worker process doing the episode's assignment searches.

    Args:
        solver: The waypoint slot backend (sent to the worker by pickling).
        options: Search settings.
        limits: The bounds of the worker's candidate solves.

    Raises:
        GocError: The solver cannot be sent to a process (not picklable), or the process
            could not be started.
    """

    def __init__(self, solver: WaypointSolver, options: SearchOptions, limits: SolveLimits) -> None:
        parent, child = multiprocessing.Pipe()
        self._conn: Connection = parent
        try:
            self.process = subprocess.Popen(
                [sys.executable, "-c", _BOOT, str(child.fileno())],
                pass_fds=(child.fileno(),),
                stdin=subprocess.DEVNULL,
                env={**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)},
                start_new_session=True,
            )
        except OSError as exc:
            parent.close()
            raise GocError(f"cannot start a search worker: {exc}") from exc
        finally:
            child.close()
        try:
            parent.send((solver, options, limits))
        except (pickle.PicklingError, TypeError, AttributeError) as exc:
            self.close()
            raise GocError(
                f"waypoint solver {type(solver).__name__} cannot be sent to a search worker "
                f"({exc}); use planner.search_workers=0"
            ) from exc
        except OSError as exc:
            self.close()
            raise GocError(f"cannot reach the new search worker: {exc}") from exc
        self.job = 0
        """The number of the last search started."""
        self.busy = False
        """A search was sent and its reply has not come back."""
        self.epoch = -1
        """The ``R`` epoch of the data last sent."""
        self._task: TaskGraph | None = None

    def start(
        self,
        ctx: WaypointContext,
        incumbent: tuple[int, ...],
        warm: Warm,
        epoch: int,
        urgent: bool = False,
    ) -> None:
        """Start a search on ``ctx`` (the worker drops one it is still at work on).

        ``urgent``: the incumbent has no feasible plan (see :class:`SearchRequest`).
        """
        self.job += 1
        self._send_task(ctx.task)
        self._send(SearchRequest(self.job, CycleData.of(ctx), incumbent, warm, urgent))
        self.busy, self.epoch = True, epoch

    def update(
        self, ctx: WaypointContext, incumbent: tuple[int, ...], warm: Warm, epoch: int
    ) -> None:
        """Give the search at work the data of a new ``R``."""
        self._send_task(ctx.task)
        self._send(DataUpdate(self.job, CycleData.of(ctx), incumbent, warm))
        self.epoch = epoch

    def _send_task(self, task: TaskGraph) -> None:
        """Send ``task`` unless it is the one the worker has (the messages leave it out).

        The task is most of a context's size (66 kB of 71 kB at (50, 10)); without it a
        message is a few kB, and many fit in the pipe while the worker is in a step.
        """
        if task is not self._task:
            self._send(TaskMessage(task))
            self._task = task

    def poll(self) -> SearchReply | None:
        """The current search's reply if it has come, without waiting.

        Raises:
            WorkerLostError: The worker died or its pipe broke.
        """
        try:
            while self._conn.poll():
                reply = self._conn.recv()
                if isinstance(reply, SearchReply) and reply.job == self.job:
                    self.busy = not reply.final
                    return reply
        except (EOFError, OSError) as exc:
            raise WorkerLostError(f"the search worker's pipe broke: {exc}") from exc
        code = self.process.poll()
        if code is not None:
            raise WorkerLostError(f"the search worker exited (exit code {code})")
        return None

    def close(self) -> None:
        """Stop the worker; terminate it if it does not stop within :data:`JOIN_TIMEOUT_S`."""
        with contextlib.suppress(OSError, ValueError):
            self._conn.send(STOP)
        try:
            self.process.wait(JOIN_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self._conn.close()

    def _send(self, message: object) -> None:
        try:
            self._conn.send(message)
        except (OSError, ValueError) as exc:
            raise WorkerLostError(f"cannot reach the search worker: {exc}") from exc


_in_worker = False


def in_worker() -> bool:
    """Whether this process is a search worker (a backend may want to know)."""
    return _in_worker


def main(fd: int) -> None:
    """The worker process: its setup from the pipe on file descriptor ``fd``, then :func:`serve`."""
    global _in_worker
    _in_worker = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # the control process has said what a deprecated import path says, once
    warnings.simplefilter("ignore", DeprecationWarning)
    conn = Connection(fd)
    try:
        solver, options, limits = conn.recv()
    except (EOFError, OSError):
        return
    serve(conn, solver, options, limits)


def serve(
    conn: Connection, solver: WaypointSolver, options: SearchOptions, limits: SolveLimits
) -> None:
    """The worker's loop: one search per request until :data:`STOP` or a closed pipe."""
    _Server(conn, solver, options, limits).run()


class _Server:
    """The worker's side of the pipe: the task it was sent, and its searches."""

    def __init__(
        self, conn: Connection, solver: WaypointSolver, options: SearchOptions, limits: SolveLimits
    ) -> None:
        self.conn, self.solver, self.options, self.limits = conn, solver, options, limits
        self.task: TaskGraph | None = None

    def run(self) -> None:
        message: Any = None
        while True:
            if message is None:
                try:
                    message = self.conn.recv()
                except (EOFError, OSError):
                    return
            if message == STOP:
                return
            if isinstance(message, TaskMessage):
                self.task, message = message.task, None
            elif isinstance(message, SearchRequest) and self.task is not None:
                message = self._search(message, message.data.on(self.task))
            else:
                message = None  # an update for a search already answered

    def _search(self, req: SearchRequest, ctx: WaypointContext) -> object | None:
        """Run one search; the message that interrupted it (a new request, a stop), if any."""
        solver, conn = self.solver, self.conn
        main = _solved_incumbent(ctx, req.incumbent, solver, req.warm)
        job = SearchJob(ctx, req.incumbent, self.options, solver, True, self.limits)
        job.update(ctx, main, req.warm, built_now=True)
        job.wants_plan = req.urgent
        inbox: list[object] = []
        early = [not req.urgent]  # whether the early reply has gone (or is not wanted)

        def allow(kind: str) -> bool:
            del kind
            if not early[0] and (found := job.provisional()) is not None:
                conn.send(_reply(req.job, found, job, final=False))
                early[0] = True
            try:
                if conn.poll():
                    inbox.append(conn.recv())
                    return False
            except (EOFError, OSError):
                inbox.append(STOP)
                return False
            return True

        while not job.run(allow):
            message = inbox.pop()
            if isinstance(message, TaskMessage):
                self.task = message.task
            elif isinstance(message, DataUpdate):
                if message.job == req.job and self.task is not None:
                    now = message.data.on(self.task)
                    main = _solved_incumbent(now, message.incumbent, solver, message.warm)
                    job.update(now, main, message.warm, built_now=False)
            else:
                return message
        conn.send(_reply(req.job, job.result, job))
        return None


def _solved_incumbent(
    ctx: WaypointContext, assign: tuple[int, ...], solver: WaypointSolver, warm: Mapping[Any, Any]
) -> Candidate | None:
    """The incumbent's candidate on ``ctx``, solved warm (``None``: no hold order)."""
    main = candidate(ctx, assign)
    if main is not None:
        solve_candidate(main, solver, warm)
    return main


def _reply(
    number: int, chosen: Candidate | None, job: SearchJob, final: bool = True
) -> SearchReply:
    """``chosen`` (a job's choice, or its first feasible candidate) as a reply."""
    if chosen is None or not np.isfinite(chosen.cost):
        return SearchReply(number, None, job.ctx.remaining, {}, float("inf"), job.solves, final)
    return SearchReply(
        number,
        chosen.assign,
        chosen.remaining,
        waypoints_of(chosen),
        score(chosen, job.options.balance),
        job.solves,
        final,
    )

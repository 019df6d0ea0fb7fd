"""Recording every subproblem a run solves, to re-solve the identical instances later.

``goc run record_problems=true`` wraps each slot's backend in a recorder; the run writes
``problems.pkl.gz`` (a gzip'd pickle of plain problem values, in solve order) into its run
directory. ``goc compare`` loads it. Pickles execute code when loaded: only load files you
made.
"""

from __future__ import annotations

import copy
import gzip
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from goc_framework.errors import GocError
from goc_framework.planning.slots import (
    HorizonSolution,
    HorizonSolver,
    TimingSolution,
    TimingSolver,
    WaypointSolution,
    WaypointSolver,
)

FORMAT = "goc-problems/1"
SLOTS = ("waypoint", "timing", "horizon")


class ProblemRecorder:
    """Collects ``(problem, initial point)`` per slot, in the order they were solved."""

    def __init__(self) -> None:
        self.instances: dict[str, list[tuple[Any, Any]]] = {s: [] for s in SLOTS}

    def wrap(self, slot: str, solver: Any) -> Any:
        """A solver of the same slot that records each problem before delegating."""
        wrappers = {"waypoint": _Waypoint, "timing": _Timing, "horizon": _Horizon}
        return wrappers[slot](solver, self.instances[slot])

    def save(self, path: Path, meta: dict[str, Any] | None = None) -> None:
        """Write the recorded instances to ``path`` (gzip'd pickle)."""
        data = {"format": FORMAT, "meta": meta or {}, "instances": self.instances}
        with gzip.open(path, "wb", compresslevel=3) as f:
            pickle.dump(data, f, protocol=pickle.HIGHEST_PROTOCOL)


def load_problems(path: Path) -> dict[str, Any]:
    """Read a file written by :meth:`ProblemRecorder.save`.

    Raises:
        GocError: The file is missing, corrupt or not a problems file.
    """
    try:
        with gzip.open(path, "rb") as f:
            data = pickle.load(f)  # only files this tool wrote
    except FileNotFoundError:
        raise GocError(f"{path}: no such problems file") from None
    except (OSError, EOFError, pickle.UnpicklingError) as exc:
        raise GocError(f"{path}: not a readable problems file ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise GocError(f"{path}: not a goc problems file (expected format {FORMAT})")
    return data


class _Waypoint(WaypointSolver):
    def __init__(self, inner: WaypointSolver, sink: list[tuple[Any, Any]]) -> None:
        self.inner, self.sink, self.name = inner, sink, inner.name

    def solve(self, problem: Any, w0: np.ndarray) -> WaypointSolution:
        # a copy: the cycle refreshes a waypoint problem in place between events
        self.sink.append((copy.deepcopy(problem), np.array(w0, copy=True)))
        return self.inner.solve(problem, w0)


class _Timing(TimingSolver):
    def __init__(self, inner: TimingSolver, sink: list[tuple[Any, Any]]) -> None:
        self.inner, self.sink, self.name = inner, sink, inner.name

    def solve(self, problem: Any) -> TimingSolution:
        self.sink.append((problem, None))
        return self.inner.solve(problem)


class _Horizon(HorizonSolver):
    def __init__(self, inner: HorizonSolver, sink: list[tuple[Any, Any]]) -> None:
        self.inner, self.sink, self.name = inner, sink, inner.name

    def solve(self, problem: Any) -> HorizonSolution:
        self.sink.append((problem, None))
        return self.inner.solve(problem)

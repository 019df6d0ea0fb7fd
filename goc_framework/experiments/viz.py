"""``viz=NAME``: building a run's visualiser and letting it see the solvers' calls.

The visualiser is a plugin of the ``goc_framework.viz`` entry-point group
(:class:`~goc_framework.interfaces.viz.Visualizer`); ``viz=none`` (the default) builds none.
A run with a visualiser wraps each solver slot's backend in a :class:`SolveTap` that keeps
the cycle's ``(problem, solution)`` pairs, so the visualiser sees the timed splines and the
horizon without the planner exposing them; the tap hands the solver's results through
unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from goc_framework import registry
from goc_framework.errors import PluginError, choices
from goc_framework.interfaces.viz import Solve, Visualizer
from goc_framework.planning.slots import (
    HorizonSolution,
    HorizonSolver,
    SolveLimits,
    TimingSolution,
    TimingSolver,
    WaypointSolution,
    WaypointSolver,
)

NONE = "none"
"""The ``viz`` name that builds no visualiser."""
PROVIDED_BY = {"rerun": "goc-rerun"}
"""Visualisers of this project's own plugin distributions, named when one is missing."""


class SolveTap:
    """The solver calls of the current cycle, per slot (``waypoint``, ``timing``, ``horizon``)."""

    def __init__(self) -> None:
        self.calls: dict[str, list[Solve]] = {"waypoint": [], "timing": [], "horizon": []}

    def wrap(self, slot: str, solver: Any) -> Any:
        """A solver of the same slot that keeps each ``(problem, solution)`` it returns."""
        kinds = {"waypoint": _Waypoint, "timing": _Timing, "horizon": _Horizon}
        return kinds[slot](solver, self.calls[slot])

    def drain(self) -> dict[str, Sequence[Solve]]:
        """The calls since the last drain, per slot; the tap starts empty again."""
        out: dict[str, Sequence[Solve]] = {slot: list(calls) for slot, calls in self.calls.items()}
        for calls in self.calls.values():
            calls.clear()
        return out


class _Waypoint(WaypointSolver):
    def __init__(self, inner: WaypointSolver, sink: list[Solve]) -> None:
        self.inner, self.sink, self.name = inner, sink, inner.name

    def solve(self, problem: Any, w0: np.ndarray) -> WaypointSolution:
        sol = self.inner.solve(problem, w0)
        self.sink.append((problem, sol))
        return sol

    def solve_until(self, problem: Any, w0: np.ndarray, deadline: float) -> WaypointSolution:
        sol = self.inner.solve_until(problem, w0, deadline)
        self.sink.append((problem, sol))
        return sol

    def solve_within(self, problem: Any, w0: np.ndarray, limits: SolveLimits) -> WaypointSolution:
        sol = self.inner.solve_within(problem, w0, limits)
        self.sink.append((problem, sol))
        return sol


class _Timing(TimingSolver):
    def __init__(self, inner: TimingSolver, sink: list[Solve]) -> None:
        self.inner, self.sink, self.name = inner, sink, inner.name

    def solve(self, problem: Any) -> TimingSolution:
        sol = self.inner.solve(problem)
        self.sink.append((problem, sol))
        return sol


class _Horizon(HorizonSolver):
    def __init__(self, inner: HorizonSolver, sink: list[Solve]) -> None:
        self.inner, self.sink, self.name = inner, sink, inner.name

    def solve(self, problem: Any) -> HorizonSolution:
        sol = self.inner.solve(problem)
        self.sink.append((problem, sol))
        return sol


def build_visualizer(name: str, params: Mapping[str, Any], run_dir: Path) -> Visualizer | None:
    """The visualiser ``viz=name`` selects, writing into ``run_dir`` (``None`` for ``none``).

    Args:
        name: The plugin's name (``rerun``) or ``none``.
        params: Its config node's other keys (its constructor's keywords).
        run_dir: The run directory it writes into.

    Raises:
        PluginError: An unknown name (listing the installed ones and ``none``; for a
            visualiser of this project whose distribution is missing, how to install it),
            or a plugin that fails to load.
        ConfigError: A parameter it does not take or cannot use (named ``viz.KEY``).
    """
    if name == NONE:
        return None
    installed = registry.available("viz")
    if name not in installed:
        hint = ""
        if name in PROVIDED_BY:
            dist = PROVIDED_BY[name]
            hint = (
                f" (provided by the {dist} distribution, which is not installed: "
                f"pip install -c constraints.txt -e plugins/{dist.replace('-', '_')})"
            )
        raise PluginError(
            f"viz={name!r}: no such visualiser{hint}; valid: {choices([NONE, *installed])}"
        )
    viz = registry.create("viz", name, config_key="viz", run_dir=run_dir, **params)
    if not isinstance(viz, Visualizer):
        raise PluginError(
            f"viz={name!r} ({installed[name].value}) is not a Visualizer (got {type(viz).__name__})"
        )
    return viz

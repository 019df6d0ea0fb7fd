"""GoC-MPC as a planner plugin (entry point ``goc_mpc``): options in, one cycle per step."""

from __future__ import annotations

import dataclasses
import logging
import numbers
from collections.abc import Mapping, Sequence
from typing import Any

from goc_framework.errors import ConfigError
from goc_framework.interfaces.planner import Clocks, CycleOutput, Planner, safer
from goc_framework.interfaces.world import Observation
from goc_framework.model.graph import TaskGraph
from goc_framework.mpc.cycle import GocMpc
from goc_framework.mpc.options import CycleOptions
from goc_framework.planning.slots import HorizonSolver, TimingSolver, WaypointSolver

log = logging.getLogger(__name__)


class GocMpcPlanner(Planner):
    """Graph-of-Constraints MPC (paper Algorithm 1).

    Args:
        waypoint_solver: Slot 1 backend.
        timing_solver: Slot 2 backend.
        horizon_solver: Slot 3 backend.
        clocks: The clocks the controller measures with (a Python argument, not a
            configuration key; default: the system clocks,
            :data:`~goc_framework.interfaces.planner.SYSTEM_CLOCKS`).
        **options: Fields of :class:`~goc_framework.mpc.options.CycleOptions`.

    Raises:
        ConfigError: An unknown option, or one out of its range (naming ``planner.NAME``).
    """

    name = "goc_mpc"

    def __init__(
        self,
        waypoint_solver: WaypointSolver,
        timing_solver: TimingSolver,
        horizon_solver: HorizonSolver,
        clocks: Clocks | None = None,
        **options: Any,
    ) -> None:
        valid = set(CycleOptions.__dataclass_fields__)
        unknown = set(options) - valid
        if unknown:
            raise ConfigError(
                f"planner goc_mpc has no option(s) {sorted(unknown)}; valid: {sorted(valid)}"
            )
        for key in ("v_max", "a_max"):
            if key in options:
                options[key] = _limits(options[key])
        self.options = CycleOptions(**options)
        self.solvers = (waypoint_solver, timing_solver, horizon_solver)
        self.clocks = clocks
        self.mpc: GocMpc | None = None

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        """The Hydra node defaults: every field of :class:`CycleOptions`."""
        return {
            k: list(v) if isinstance(v, tuple) else v
            for k, v in dataclasses.asdict(CycleOptions()).items()
        }

    def adopt_margins(self, margins: Mapping[str, float]) -> None:
        """Move the options a world names (``min_distance``, ...) to its safer values."""
        fields = CycleOptions.__dataclass_fields__
        raised: dict[str, Any] = {
            k: float(v)
            for k, v in margins.items()
            if k in fields and safer(k, float(v), float(getattr(self.options, k)))
        }
        if raised:
            log.info("planner goc_mpc: the world raises %s", raised)
            self.options = dataclasses.replace(self.options, **raised)

    def reset(self, task: TaskGraph, obs: Observation) -> None:
        """Build the controller for ``task`` and reset its state (the previous one closed)."""
        self.close()
        self.mpc = GocMpc(task, *self.solvers, options=self.options, clocks=self.clocks)
        self.mpc.reset(obs)
        self.status, self.reason = "running", ""

    def step(self, obs: Observation) -> CycleOutput:
        """Run one GoC-MPC cycle."""
        assert self.mpc is not None, "reset() first"
        out = self.mpc.step(obs)
        self.status, self.reason = self.mpc.status, self.mpc.reason
        return out

    def close(self) -> None:
        """Stop the controller's search worker, if any."""
        if self.mpc is not None:
            self.mpc.close()


def _limits(value: Any) -> Any:
    """A list of numbers (``v_max``, ``a_max``) as a tuple of floats; anything else as it is.

    What is not a list of numbers is left to :class:`CycleOptions`, whose check names the
    option and what it takes (``planner.v_max must be 4 positive numbers (finite), got
    'abc'``).
    """
    if isinstance(value, Sequence) and not isinstance(value, str):
        items = tuple(value)
        real = all(isinstance(x, numbers.Real) and not isinstance(x, bool) for x in items)
        return tuple(float(x) for x in items) if real else items
    return value

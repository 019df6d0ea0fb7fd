"""The public plugin API of goc-framework: every name a plugin author needs, in one place.

A plugin imports only from this module. Its names follow semantic versioning: within a
minor series (``0.2.x``) none disappears or changes meaning; a name that moves keeps an
alias that warns (``DeprecationWarning``) for one minor series, and ``CHANGELOG.md`` says
so. Everything else in ``goc_framework`` is internal and may move between releases.

The groups:

- the three solver slots (:mod:`goc_framework.planning.slots`): ``WaypointSolver``,
  ``TimingSolver``, ``HorizonSolver``, each with its problem and its solution, the
  neutral sparse form of the horizon QP a native backend updates in place, and
  ``SolveLimits``, the bounds a planner with a cycle budget puts on a waypoint solve
  (``WaypointSolver.solve_within``);
- worlds and what passes through them: ``World``, ``Observation``, ``Command``,
  ``Evaluation``, ``TrackingLimits``;
- perception: ``Perception``, ``Segmenter`` with its ``Mask`` and ``ObjectInfo``;
- planners and visualisers: ``Planner``, ``CycleRecord``, ``CycleOutput``, ``Clocks``,
  ``Visualizer``, ``CycleView``, ``EpisodeStart``;
- the task: ``TaskGraph``, ``load_task`` and ``Workspace`` (an agent's reachable set, which
  a world gives through ``World.workspaces``);
- the events, the errors (one root, :class:`GocError`) and the option-check helpers a
  plugin's constructor uses to reject a bad parameter by name.
"""

from __future__ import annotations

from goc_framework.errors import (
    ConfigError,
    GocError,
    ParameterError,
    PluginError,
    SolverError,
    TaskFileError,
    choices,
)
from goc_framework.interfaces.events import (
    Backtrack,
    Disturbance,
    Event,
    Infeasible,
    Progress,
    Reassign,
    TrackingFault,
)
from goc_framework.interfaces.options import (
    check_options,
    choice_param,
    flag_param,
    integer_param,
    mapping_param,
    real_param,
)
from goc_framework.interfaces.perception import Perception
from goc_framework.interfaces.planner import (
    SYSTEM_CLOCKS,
    Clocks,
    CycleOutput,
    CycleRecord,
    Planner,
)
from goc_framework.interfaces.viz import CycleView, EpisodeStart, Visualizer
from goc_framework.interfaces.world import (
    Command,
    Evaluation,
    Observation,
    TrackingLimits,
    World,
    agent_index,
    check_command,
    check_disturbance,
)
from goc_framework.model.graph import TaskGraph
from goc_framework.model.task_file import load_task
from goc_framework.model.workspace import Workspace
from goc_framework.perception.segmenters.base import Mask, ObjectInfo, Segmenter
from goc_framework.planning.problems.horizon import (
    HorizonLimits,
    HorizonProblem,
    HorizonQPStructure,
    HorizonQPValues,
    HorizonSolution,
    SparseQP,
    horizon_qp_structure,
    horizon_qp_values,
)
from goc_framework.planning.problems.timing import TimingProblem, TimingSolution
from goc_framework.planning.problems.waypoint import WaypointProblem, WaypointSolution
from goc_framework.planning.slots import HorizonSolver, SolveLimits, TimingSolver, WaypointSolver

API_VERSION = "0.2"
"""The minor series whose names this module promises (``major.minor``)."""

__all__ = [
    "API_VERSION",
    "SYSTEM_CLOCKS",
    "Backtrack",
    "Clocks",
    "Command",
    "ConfigError",
    "CycleOutput",
    "CycleRecord",
    "CycleView",
    "Disturbance",
    "EpisodeStart",
    "Evaluation",
    "Event",
    "GocError",
    "HorizonLimits",
    "HorizonProblem",
    "HorizonQPStructure",
    "HorizonQPValues",
    "HorizonSolution",
    "HorizonSolver",
    "Infeasible",
    "Mask",
    "ObjectInfo",
    "Observation",
    "ParameterError",
    "Perception",
    "Planner",
    "PluginError",
    "Progress",
    "Reassign",
    "Segmenter",
    "SolveLimits",
    "SolverError",
    "SparseQP",
    "TaskFileError",
    "TaskGraph",
    "TimingProblem",
    "TimingSolution",
    "TimingSolver",
    "TrackingFault",
    "TrackingLimits",
    "Visualizer",
    "WaypointProblem",
    "WaypointSolution",
    "WaypointSolver",
    "Workspace",
    "World",
    "agent_index",
    "check_command",
    "check_disturbance",
    "check_options",
    "choice_param",
    "choices",
    "flag_param",
    "horizon_qp_structure",
    "horizon_qp_values",
    "integer_param",
    "load_task",
    "mapping_param",
    "real_param",
]

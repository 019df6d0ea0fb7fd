"""The walk of one observation through one cycle: ``GocMpc.step`` calls out, nothing calls back.

The stages of a cycle live in modules of their own and return values; following one
observation through :meth:`~goc_framework.mpc.cycle.GocMpc.step` (a cycle that solves all
three slots and, with a budget, works on the search) runs code of ``mpc/cycle.py`` in few
frames: ``step`` and the helpers it calls, never a callback from a stage.
"""

import sys
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np
from goc_test_helpers import observe
from test_cycle import PICK_PLACE

from goc_framework import load_task
from goc_framework.mpc import cycle
from goc_framework.mpc.cycle import GocMpc
from goc_framework.mpc.options import CycleOptions

MAX_ENTRIES = 5
"""The most times one cycle may enter ``mpc/cycle.py`` (the issue's bound)."""

TASK = PICK_PLACE


def entries(mpc: GocMpc, obs: Any) -> tuple[int, list[str]]:
    """How many frames of ``cycle.py`` code ``mpc.step(obs)`` runs, and their functions.

    Every call into ``cycle.py`` counts, from outside it (a stage calling back) or from
    within (``step`` calling its helpers).
    """
    here = str(Path(cycle.__file__).resolve())
    entered: list[str] = []

    def profile(frame: FrameType, event: str, arg: object) -> None:
        if event == "call" and str(Path(frame.f_code.co_filename).resolve()) == here:
            entered.append(frame.f_code.co_name)

    sys.setprofile(profile)
    try:
        mpc.step(obs)
    finally:
        sys.setprofile(None)
    return len(entered), entered


def test_one_cycle_enters_cycle_py_at_most_five_times(solvers) -> None:
    mpc = GocMpc(load_task(TASK), *solvers, options=CycleOptions(cycle_budget=0.05))
    first = observe([[0.0, -0.3, 0.2, 0.0], [0.3, 0.4, 0.2, 0.0]], {"box": np.zeros(3)})
    mpc.reset(first)
    mpc.step(first)
    obs = observe([[0.0, -0.29, 0.2, 0.0], [0.3, 0.4, 0.2, 0.0]], {"box": np.zeros(3)}, t=0.05)
    n, where = entries(mpc, obs)
    assert n <= MAX_ENTRIES, where
    assert where[0] == "step"
    assert set(where) <= {"step", "_follow", "_solve_timing"}, where
    assert mpc.state.cand is not None  # the cycle followed a plan (all three slots ran)

"""The paper's reported results (Tables I-V), to print beside ours.

Figures as published (mean and standard deviation; times in seconds, lengths in metres);
Table IV reports no max time, Table V (GoC-MPC on recorded real-robot runs) no length.
"""

from __future__ import annotations

from typing import Any

PaperRow = dict[str, Any]

TABLES: dict[str, dict[str, PaperRow]] = {
    "table1": {
        "goc_mpc": {
            "success": "10/10",
            "max_time": (0.520, 0.311),
            "avg_time": (0.108, 0.012),
            "length": (2.54, 0.216),
        },
        "rekep": {
            "success": "7/10",
            "max_time": (8.38, 0.062),
            "avg_time": (7.11, 0.186),
            "length": (4.75, 2.59),
        },
    },
    "table2": {
        "goc_mpc": {
            "success": "10/10",
            "max_time": (0.512, 0.328),
            "avg_time": (0.216, 0.064),
            "length": (1.94, 0.742),
        },
        "rekep": {
            "success": "6/10",
            "max_time": (12.01, 0.966),
            "avg_time": (8.49, 0.413),
            "length": (3.20, 2.08),
        },
    },
    "table3": {
        "goc_mpc": {
            "success": "10/10",
            "max_time": (0.161, 0.093),
            "avg_time": (0.052, 0.007),
            "length": (6.89, 0.938),
        },
        "rekep": {
            "success": "10/10",
            "max_time": (12.36, 6.180),
            "avg_time": (3.29, 0.331),
            "length": (7.53, 0.892),
        },
    },
    "table4": {
        "5x2": {"success": "5/5", "avg_time": (0.319, 0.055), "length": (10.95, 1.35)},
        "8x2": {"success": "5/5", "avg_time": (0.976, 0.196), "length": (18.53, 3.83)},
        "11x2": {"success": "4/5", "avg_time": (2.462, 0.516), "length": (27.532, 4.445)},
        "5x3": {"success": "5/5", "avg_time": (0.365, 0.103), "length": (12.19, 1.14)},
        "8x3": {"success": "4/5", "avg_time": (1.23, 0.363), "length": (21.50, 4.11)},
        "11x3": {"success": "4/5", "avg_time": (2.650, 1.051), "length": (30.570, 3.783)},
        "5x4": {"success": "5/5", "avg_time": (0.513, 0.184), "length": (14.22, 1.27)},
        "8x4": {"success": "4/5", "avg_time": (1.43, 0.243), "length": (22.70, 2.57)},
        "11x4": {"success": "5/5", "avg_time": (3.594, 1.052), "length": (33.480, 3.998)},
    },
    "table5": {
        "block_stacking": {
            "success": "3/5",
            "max_time": (0.493, 0.018),
            "avg_time": (0.093, 0.027),
        },
        "pick_and_pour": {"success": "5/5", "max_time": (0.373, 0.071), "avg_time": (0.065, 0.012)},
        "cloth_folding": {"success": "5/5", "max_time": (0.134, 0.009), "avg_time": (0.057, 0.002)},
    },
}
"""Table -> row key (planner, ``NxM`` for Table IV, task for Table V) -> reported figures."""

TASK_TABLES = {
    ("block_stacking", "none"): "table1",
    ("pick_and_pour", "none"): "table2",
    ("block_stacking", "knock_out"): "table3",
    ("block_stacking", "mix"): "table3",
}
"""(task, disturbance) -> the paper table it reproduces."""


def paper_row(
    task: str, disturbance: str, planner: str, replay: bool = False
) -> tuple[str, PaperRow] | None:
    """The paper's row matching one of our conditions, with its table's name.

    Replays of recorded runs (``replay``) match Table V by task (GoC-MPC only).
    """
    if replay:
        row = TABLES["table5"].get(task)
        return ("table5", row) if row and planner == "goc_mpc" else None
    if task.startswith("multi_stacking_"):
        row = TABLES["table4"].get(task.removeprefix("multi_stacking_"))
        return ("table4", row) if row and planner == "goc_mpc" else None
    table = TASK_TABLES.get((task, disturbance))
    if table is None or planner not in TABLES[table]:
        return None
    return table, TABLES[table][planner]

"""Reading a run's ``run.rrd`` back with Rerun's own Python API (``rr.chunk.RrdReader``).

Used by this plugin's tests as the independent reader of what the recorder wrote.
"""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from datetime import timedelta
from pathlib import Path
from typing import Any

import rerun as rr


class Recording:
    """The rows of each entity of an ``.rrd`` file, column by column, in time order.

    Attributes:
        paths: The entity paths (``/world/bodies``, ...).
        rows: Entity path -> number of rows (over all its chunks).
    """

    def __init__(self, path: Path) -> None:
        store = rr.chunk.RrdReader(str(path)).store()
        self.paths = set(store.schema().entity_paths())
        self.rows: dict[str, int] = defaultdict(int)
        self._columns: dict[str, dict[str, list[Any]]] = defaultdict(lambda: defaultdict(list))
        for chunk in store.stream().to_chunks():
            self._add(chunk.entity_path, chunk.to_record_batch())
        for cols in self._columns.values():  # chunks are not in time order: sort by cycle
            if "cycle" in cols:
                order = sorted(range(len(cols["cycle"])), key=lambda i: cols["cycle"][i])
                for name in list(cols):
                    cols[name] = [cols[name][i] for i in order]

    def _add(self, entity: str, batch: Any) -> None:
        """Append a chunk's rows; columns it lacks get ``None`` so that rows stay aligned."""
        cols, before = self._columns[entity], self.rows[entity]
        names = [n for n in batch.schema.names if n != "log_time" and not n.startswith("rerun.")]
        for name in names:  # the wall clock of logging and row ids are not the run's data
            cols[name] = cols.get(name, [None] * before) + batch.column(name).to_pylist()
        for name in set(cols) - set(names):
            cols[name] += [None] * batch.num_rows
        self.rows[entity] = before + batch.num_rows

    def column(self, entity: str, name: str) -> list[Any]:
        """Every row's value of column ``name`` (``TextLog:text``, ``cycle``, ...) of ``entity``."""
        return self._columns[entity][name]

    def seconds(self, entity: str) -> list[float]:
        """Every row's ``world_time`` [s]."""
        return [t / timedelta(seconds=1) for t in self.column(entity, "world_time")]

    def scalars(self, entity: str) -> list[float]:
        """A scalar series' values in cycle order."""
        return [v[0] for v in self.column(entity, "Scalars:scalars")]


def run_outputs(run_dir: Path) -> tuple[list[dict[str, str]], list[dict[str, Any]]]:
    """``cycles.csv`` rows and ``events.json`` records of a run directory."""
    with (run_dir / "cycles.csv").open() as f:
        cycles = list(csv.DictReader(f))
    return cycles, json.loads((run_dir / "events.json").read_text())

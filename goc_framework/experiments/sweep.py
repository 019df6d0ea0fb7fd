"""A sweep, seen from the launching process: a Hydra callback (``hydra.callbacks.goc_sweep``).

At the start of a multirun it

- makes ``hydra.sweep.dir`` absolute (resolved once, ``${now:...}`` included) and passes
  it to every job as an override, so jobs that a launcher starts in another working
  directory (Ray workers, cluster jobs) write where the sweep was launched;
- clears the job markers an earlier sweep left in that directory;
- counts the sweep's jobs (for Hydra's basic sweeper) and, when wanted (``progress``),
  shows a bar of jobs done out of the total, fed by the markers the jobs drop
  (:mod:`goc_framework.experiments.jobs`); a launcher whose jobs cannot see the sweep directory
  leaves the bar still.

At its end it logs a summary and keeps it for ``goc run`` (:func:`last_summary`), which
exits 1 when a job raised, 2 when jobs failed only on bad input.
"""

from __future__ import annotations

import logging
import math
import re
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf, open_dict, read_write

from goc_framework.experiments import jobs
from goc_framework.experiments.progress import sweep_bar, wanted

log = logging.getLogger("goc.sweep")

BASIC_SWEEPER = "hydra._internal.core_plugins.basic_sweeper.BasicSweeper"


@dataclass
class SweepSummary:
    """How a sweep's jobs ended.

    Attributes:
        sweep_dir: The sweep directory.
        total: Number of jobs, when the sweeper's size is known.
        marks: Every job marker (``{num, dir, status, error}``).
    """

    sweep_dir: Path
    total: int | None
    marks: list[dict[str, Any]] = field(default_factory=list)

    def count(self, *statuses: str) -> int:
        """Jobs that ended with one of ``statuses``."""
        return sum(m.get("status") in statuses for m in self.marks)

    @property
    def failed(self) -> list[dict[str, Any]]:
        """Markers of the jobs that failed."""
        return [m for m in self.marks if m.get("status") in ("error", "config_error")]

    @property
    def exit_code(self) -> int:
        """0: every job ran; 1: a job raised; 2: jobs failed only on bad input (GocError)."""
        if self.count("error"):
            return 1
        return 2 if self.count("config_error") else 0

    def text(self) -> str:
        """One line: jobs finished, skipped, failed and unaccounted for."""
        ended = len(self.marks)
        parts = [
            f"{self.count('ok')} ran",
            f"{self.count('skipped')} skipped (already finished)",
            f"{len(self.failed)} failed",
        ]
        if self.total is not None and ended < self.total:
            parts.append(f"{self.total - ended} unaccounted for (no marker)")
        size = self.total if self.total is not None else ended
        return f"sweep {self.sweep_dir}: {size} jobs: " + ", ".join(parts)


_last: SweepSummary | None = None
_active: SweepCallback | None = None


def last_summary() -> SweepSummary | None:
    """The summary of the last sweep that ended in this process (``None``: none did)."""
    return _last


def reset() -> None:
    """Forget the last summary (before a new sweep)."""
    global _last
    _last = None
    stop_bar()


def stop_bar() -> None:
    """Stop the progress bar of a sweep that ended without its end callback (it raised)."""
    if _active is not None:
        _active.stop()


def count_jobs(config: DictConfig) -> int | None:
    """Number of jobs the sweep will launch, for Hydra's basic sweeper (else ``None``).

    Args:
        config: The multirun's configuration.

    Returns:
        The product of the sweep lengths of ``hydra.sweeper.params`` and the command
        line's overrides, or ``None`` for another sweeper or a sweep it cannot parse here.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    if OmegaConf.select(config, "hydra.sweeper._target_") != BASIC_SWEEPER:
        return None
    params = OmegaConf.select(config, "hydra.sweeper.params") or {}
    args = [f"{k}={v}" for k, v in params.items()]
    args += list(OmegaConf.select(config, "hydra.overrides.task") or [])
    try:
        overrides = OverridesParser.create().parse_overrides(args)
        lengths: dict[str, int] = {}
        for o in overrides:
            key = o.get_key_element()
            lengths[key] = len(list(o.sweep_string_iterator())) if o.is_discrete_sweep() else 1
    except Exception:  # glob() sweeps need the config loader; the bar then has no total
        return None
    return math.prod(lengths.values())


def _quote(text: str) -> str:
    """``text`` as a quoted value of a Hydra override.

    In Hydra's quoted strings a backslash escapes only a quote or backslashes before one
    (or before the closing quote), so only those are doubled.
    """
    doubled = re.sub(r"(\\+)(?='|$)", lambda m: 2 * m.group(1), text)
    return "'" + doubled.replace("'", "\\'") + "'"


def absolute_sweep_dir(config: DictConfig) -> Path:
    """Resolve ``hydra.sweep.dir`` to an absolute path and make every job use it.

    Args:
        config: The multirun's configuration (changed in place).

    Returns:
        The absolute sweep directory.
    """
    sweep_dir = Path(str(config.hydra.sweep.dir)).absolute()
    with read_write(config.hydra), open_dict(config.hydra):
        config.hydra.sweep.dir = str(sweep_dir)
        config.hydra.overrides.hydra.append(f"hydra.sweep.dir={_quote(str(sweep_dir))}")
    return sweep_dir


class SweepCallback(Callback):
    """Absolute sweep directory, job progress bar and failure summary of a multirun.

    Args:
        poll_s: How often the bar counts the jobs' markers [s].
    """

    def __init__(self, poll_s: float = 0.5) -> None:
        self.poll_s = poll_s
        self.sweep_dir: Path | None = None
        self.total: int | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __getstate__(self) -> dict[str, Any]:
        """Only the settings travel to the jobs (launchers pickle the callbacks)."""
        return {"poll_s": self.poll_s}

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Rebuild an idle callback from its settings."""
        self.__init__(**state)  # type: ignore[misc]

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        """Fix the sweep directory, clear old markers, start the bar."""
        global _active
        self.sweep_dir = absolute_sweep_dir(config)
        jobs.clear_marks(self.sweep_dir)
        self.total = count_jobs(config)
        if wanted(OmegaConf.select(config, "progress", default=None)):
            self._stop.clear()
            self._thread = threading.Thread(target=self._poll, name="goc-sweep-bar", daemon=True)
            self._thread.start()
            _active = self

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        """Stop the bar, log and keep the summary."""
        global _last
        self.stop()
        if self.sweep_dir is None:
            return
        _last = SweepSummary(self.sweep_dir, self.total, jobs.read_marks(self.sweep_dir))
        log.info("%s", _last.text())
        for m in _last.failed:
            log.error("failed job %s: %s (%s/metrics.json)", m["num"], m["error"], m["dir"])

    def stop(self) -> None:
        """Stop the progress bar, if one runs."""
        global _active
        if self._thread is not None:
            self._stop.set()
            self._thread.join(timeout=5.0)
            self._thread = None
        if _active is self:
            _active = None

    def _poll(self) -> None:
        assert self.sweep_dir is not None
        bar = sweep_bar(self.total)
        try:
            while True:
                stopping = self._stop.wait(self.poll_s)
                done = jobs.count_marks(self.sweep_dir)
                if done != bar.n:
                    bar.update(done - bar.n)
                if stopping:
                    break
        finally:
            bar.close()

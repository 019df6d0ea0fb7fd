"""A sweep, seen from the launching process: a Hydra callback (``hydra.callbacks.goc_sweep``).

At the start of a multirun it

- makes ``hydra.sweep.dir`` absolute (resolved once, ``${now:...}`` included) and passes
  it to every job as an override, so jobs that a launcher starts in another working
  directory (Ray workers, cluster jobs) write where the sweep was launched;
- clears the job markers an earlier sweep left in that directory;
- counts the sweep's jobs (for Hydra's basic sweeper) and logs how many it will run;
- has Hydra's basic sweeper, with its basic launcher, compose and launch the jobs in
  batches of :data:`BATCH_SIZE` (``hydra.sweeper.max_batch_size``, unless set), so that
  the first job of a huge sweep (``seed=range(0,100000)``) starts at once instead of
  after every job was composed;
- tells every job which keys the sweep sweeps (:data:`SWEPT_ENV`), so that its log lines
  name the job's swept values (:func:`swept_values`);
- counts the sweep's jobs and, when wanted (``progress``),
  shows a bar of jobs done out of the total, fed by the markers the jobs drop
  (:mod:`goc_framework.experiments.jobs`); a launcher whose jobs cannot see the sweep directory
  leaves the bar still.

At its end it logs a summary and keeps it for ``goc run`` (:func:`last_summary`), which
exits 1 when a job crashed (raised anything but a :class:`~goc_framework.errors.GocError`),
2 when jobs failed only on bad input (a ``GocError``: a swept ``seed=abc``, a task file
that does not validate). The summary lists each failed job with its overrides, read from
its run directory (``.hydra/overrides.yaml``), and whether it failed on bad input or
crashed.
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
BASIC_LAUNCHER = "hydra._internal.core_plugins.basic_launcher.BasicLauncher"
BATCH_SIZE = 8
"""Jobs the basic sweeper composes (and checks) at a time with the basic launcher."""
SWEPT_ENV = "GOC_SWEPT_KEYS"
"""Environment variable of a job (``hydra.job.env_set``): the sweep's swept keys, ``a,b``."""


BAD_INPUT = "config_error"
"""Marker status of a job that failed on bad input (it raised a ``GocError``)."""
CRASHED = "error"
"""Marker status of a job that crashed (it raised anything else)."""


@dataclass
class SweepSummary:
    """How a sweep's jobs ended.

    Attributes:
        sweep_dir: The sweep directory.
        total: Number of jobs, when the sweeper's size is known.
        marks: Every job marker (``{num, dir, status, error}``).
        output_subdir: Hydra's ``hydra.output_subdir`` of the jobs (where each run
            directory keeps ``overrides.yaml``; ``None``: none kept).
    """

    sweep_dir: Path
    total: int | None
    marks: list[dict[str, Any]] = field(default_factory=list)
    output_subdir: str | None = ".hydra"

    def count(self, *statuses: str) -> int:
        """Jobs that ended with one of ``statuses``."""
        return sum(m.get("status") in statuses for m in self.marks)

    @property
    def failed(self) -> list[dict[str, Any]]:
        """Markers of the jobs that failed (on bad input or crashed), by job number."""
        return [m for m in self.marks if m.get("status") in (CRASHED, BAD_INPUT)]

    @property
    def exit_code(self) -> int:
        """0: every job ran; 1: a job crashed; 2: jobs failed only on bad input (GocError)."""
        if self.count(CRASHED):
            return 1
        return 2 if self.count(BAD_INPUT) else 0

    def overrides(self, mark: dict[str, Any]) -> list[str] | None:
        """The job's command-line overrides, from its run directory (``None``: unknown)."""
        if self.output_subdir is None or not mark.get("dir"):
            return None
        path = Path(str(mark["dir"])) / self.output_subdir / "overrides.yaml"
        try:
            listed = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
        except Exception:  # a missing or unreadable file only leaves the overrides out
            return None
        return [str(o) for o in listed] if isinstance(listed, list) else None

    def describe(self, mark: dict[str, Any]) -> str:
        """One failed job: ``job 1: ERROR (bad input; overrides: seed=abc; DIR/metrics.json)``."""
        kind = "bad input" if mark.get("status") == BAD_INPUT else "crashed"
        listed = self.overrides(mark)
        shown = f"; overrides: {' '.join(listed) or '(none)'}" if listed is not None else ""
        where = f"{mark.get('dir')}/metrics.json"
        return f"job {mark.get('num')}: {mark.get('error')} ({kind}{shown}; {where})"

    def text(self) -> str:
        """One line: jobs finished, skipped, failed (on bad input, crashed) and unaccounted for."""
        ended = len(self.marks)
        kinds = [
            f"{n} {what}"
            for n, what in (
                (self.count(BAD_INPUT), "on bad input"),
                (self.count(CRASHED), "crashed"),
            )
            if n
        ]
        parts = [
            f"{self.count('ok')} ran",
            f"{self.count('skipped')} skipped (already finished)",
            f"{len(self.failed)} failed" + (f" ({', '.join(kinds)})" if kinds else ""),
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


def sweep_arguments(config: DictConfig) -> list[str]:
    """The basic sweeper's arguments: ``hydra.sweeper.params`` then the command line's.

    The command line's are taken as given, unresolved, as Hydra's multirun takes them
    (``seed=0,${nope}`` is an override's text, not an interpolation of the config).
    """
    params = OmegaConf.select(config, "hydra.sweeper.params") or {}
    args = [f"{k}={v}" for k, v in params.items()]
    task = OmegaConf.select(config, "hydra.overrides.task")
    given = OmegaConf.to_container(task, resolve=False) if task is not None else []
    return args + [str(o) for o in given]  # type: ignore[union-attr]


def sweep_jobs(
    config: DictConfig, config_loader: Any, arguments: list[str] | None = None
) -> list[list[str]] | None:
    """Every job's overrides, in job-number order, as Hydra's basic sweeper launches them.

    Args:
        config: The multirun's composed configuration.
        config_loader: Hydra's config loader (``glob()`` sweeps need it).
        arguments: The sweep's arguments (default: :func:`sweep_arguments`).

    Returns:
        One list of overrides per job, or ``None`` for another sweeper.

    Raises:
        hydra.errors.HydraException: The sweep cannot be expanded (an override that does not
            parse, a sweep the basic sweeper does not support such as ``interval()``).
    """
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    if OmegaConf.select(config, "hydra.sweeper._target_") != BASIC_SWEEPER:
        return None
    parser = OverridesParser.create(config_loader=config_loader)
    args = sweep_arguments(config) if arguments is None else arguments
    overrides = parser.parse_overrides(args)
    batches = BasicSweeper.split_arguments(overrides, max_batch_size=None)
    return [list(job) for batch in batches for job in batch]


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
    try:
        overrides = OverridesParser.create().parse_overrides(sweep_arguments(config))
        lengths: dict[str, int] = {}
        for o in overrides:
            key = o.get_key_element()
            lengths[key] = len(list(o.sweep_string_iterator())) if o.is_discrete_sweep() else 1
    except Exception:  # glob() sweeps need the config loader; the bar then has no total
        return None
    return math.prod(lengths.values())


def swept_lists(config: DictConfig, config_loader: Any = None) -> dict[str, list[str]] | None:
    """Each key of a basic-sweeper sweep and its job overrides (``seed=0``, ``seed=1``, ...).

    The keys in the order the sweeper takes them; a key that is not swept has one
    override. ``None`` for another sweeper.

    Raises:
        hydra.errors.HydraException: The sweep cannot be expanded.
    """
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    if OmegaConf.select(config, "hydra.sweeper._target_") != BASIC_SWEEPER:
        return None
    parser = OverridesParser.create(config_loader=config_loader)
    lists: dict[str, list[str]] = {}
    for o in parser.parse_overrides(sweep_arguments(config)):
        key = o.get_key_element()
        if o.is_sweep_override():
            BasicSweeper.split_arguments([o], max_batch_size=1)  # refuses interval() etc.
            lists[key] = [f"{key}={v}" for v in o.sweep_string_iterator()]
        else:
            lists[key] = [f"{key}={o.get_value_element_as_str()}"]
    return lists


def probe_jobs(lists: dict[str, list[str]]) -> list[tuple[int, list[str]]]:
    """Jobs that together use every swept value once: ``(job number, overrides)``.

    The first job, then for each swept key each of its other values with every other key
    at its first value (as many jobs as the sweep has values, not their product). The job
    numbers are the basic sweeper's (:func:`itertools.product` order).
    """
    keys = list(lists)
    sizes = [len(lists[k]) for k in keys]
    first = [lists[k][0] for k in keys]
    probes = [(0, first)]
    for i, key in enumerate(keys):
        stride = math.prod(sizes[i + 1 :])
        for j, override in enumerate(lists[key][1:], start=1):
            probes.append((j * stride, [*first[:i], override, *first[i + 1 :]]))
    return probes


def swept_keys(config: DictConfig) -> list[str]:
    """The keys a basic-sweeper sweep sweeps (more than one value), else ``[]``."""
    try:
        lists = swept_lists(config)
    except Exception:  # glob() needs the config loader; then the lines name no values
        return []
    return [k for k, v in (lists or {}).items() if len(v) > 1]


def swept_values(job_overrides: list[str], keys: str | None) -> str:
    """The job's overrides of the swept ``keys`` (``a,b``): ``disturbance=knock_out seed=1``."""
    wanted_keys = {k for k in (keys or "").split(",") if k}
    return " ".join(o for o in job_overrides if o.split("=", 1)[0] in wanted_keys)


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
        basic = OmegaConf.select(config, "hydra.sweeper._target_") == BASIC_SWEEPER
        with read_write(config.hydra), open_dict(config.hydra):
            if (
                basic
                and OmegaConf.select(config, "hydra.launcher._target_") == BASIC_LAUNCHER
                and OmegaConf.select(config, "hydra.sweeper.max_batch_size") is None
            ):
                config.hydra.sweeper.max_batch_size = BATCH_SIZE
            keys = swept_keys(config)
            if keys:
                config.hydra.overrides.hydra.append(
                    f"++hydra.job.env_set.{SWEPT_ENV}={_quote(','.join(keys))}"
                )
        if self.total is not None:
            shown = f" over {', '.join(keys)}" if keys else ""
            log.info("sweep %s: %d jobs%s", self.sweep_dir, self.total, shown)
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
        subdir = OmegaConf.select(config, "hydra.output_subdir", default=".hydra")
        _last = SweepSummary(
            self.sweep_dir,
            self.total,
            jobs.read_marks(self.sweep_dir),
            None if subdir is None else str(subdir),
        )
        log.info("%s", _last.text())
        for m in _last.failed:
            log.error("failed %s", _last.describe(m))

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

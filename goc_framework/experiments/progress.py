"""Progress on stderr: bars (tqdm) of one episode's world time and of a sweep's jobs, or lines.

Whether a bar shows is decided by :func:`wanted`: ``progress=true`` forces it,
``progress=false`` hides it, and the default (``null``) shows it when stderr is a terminal.
Where stderr is not a terminal (a log file, a CI job, a pipe) the default is a plain line
through logging every :data:`PERIOD` seconds of wall time instead of nothing
(:func:`episode_mode`): ``block_stacking seed=0: t=12.3 s of 60 s, 246 cycles``.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from tqdm import tqdm

log = logging.getLogger("goc.progress")

LINES = "lines"
"""The :func:`episode_mode` of a periodic progress line (no bar)."""
PERIOD = 10.0
"""Wall time between two progress lines [s]."""

EPISODE_FORMAT = (
    "{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s world time "
    "[{elapsed}<{remaining}{postfix}]"
)
"""World time against ``max_time``, with tqdm's ETA (an upper bound: most episodes end early)."""
SWEEP_FORMAT = "{desc}: {percentage:3.0f}%|{bar}| {n}/{total} jobs [{elapsed}<{remaining}{postfix}]"
"""Jobs done (finished, skipped or failed) against the sweep's size, with an ETA."""
SWEEP_FORMAT_UNSIZED = "{desc}: {n} jobs [{elapsed}{postfix}]"
"""For a sweeper whose number of jobs is not known in advance."""


def wanted(setting: bool | None) -> bool:
    """Whether to show a bar.

    Args:
        setting: The ``progress`` config key: ``True``, ``False`` or ``None`` (auto).

    Returns:
        ``setting`` when given, else whether stderr is a terminal.
    """
    if setting is not None:
        return bool(setting)
    return sys.stderr.isatty()


def episode_mode(setting: bool | None, multirun: bool = False) -> bool | str:
    """How an episode shows its progress.

    Args:
        setting: The ``progress`` config key: ``True``, ``False`` or ``None`` (auto).
        multirun: The episode is a sweep's job (the sweep has its own bar).

    Returns:
        ``True`` (a bar: ``progress=true``, or auto on a terminal, not in a sweep),
        :data:`LINES` (auto where stderr is not a terminal, in a sweep too: its jobs' logs
        are not a terminal's either) or ``False`` (``progress=false``, or a sweep's job where
        the sweep shows its bar).
    """
    if setting is None and not sys.stderr.isatty():
        return LINES
    return not multirun and wanted(setting)


@contextmanager
def episode_bar(
    enabled: bool | str,
    desc: str,
    max_time: float,
    *,
    clock: Callable[[], float] = time.monotonic,
    period: float = PERIOD,
) -> Iterator[Callable[[float, int], None] | None]:
    """A bar of one episode's world time; yields the ``on_step`` hook of ``run_episode``.

    Args:
        enabled: Show the bar; :data:`LINES`: log a line when the episode starts, then one
            every ``period`` seconds (by ``clock``) at the next cycle; ``False``: nothing
            (the hook is ``None``).
        desc: Label of the bar (task and seed).
        max_time: The episode's time limit [s], the bar's total.
        clock: Wall time [s] (:func:`time.monotonic`; a test passes its own).
        period: Wall time between two lines [s].

    Yields:
        ``on_step(t, cycles)``, or ``None`` when disabled.
    """
    if enabled == LINES:
        yield progress_lines(desc, max_time, clock, period)
        return
    if not enabled:
        yield None
        return
    bar = tqdm(
        total=max_time, desc=desc, bar_format=EPISODE_FORMAT, file=sys.stderr, dynamic_ncols=True
    )

    def on_step(t: float, cycles: int) -> None:
        bar.set_postfix_str(f"cycles={cycles}", refresh=False)
        bar.update(min(t, max_time) - bar.n)

    try:
        yield on_step
    finally:
        bar.refresh()
        bar.close()


def progress_lines(
    desc: str, max_time: float, clock: Callable[[], float] = time.monotonic, period: float = PERIOD
) -> Callable[[float, int], None]:
    """The ``on_step`` hook that logs ``DESC: t=12.3 s of 60 s, 246 cycles`` every ``period``.

    Logs ``DESC: started (max_time 60 s)`` first: a world may take a while before its first
    cycle (ManiSkill builds its scene).
    """
    log.info("%s: started (max_time %g s; progress every %g s)", desc, max_time, period)
    last = clock()

    def on_step(t: float, cycles: int) -> None:
        nonlocal last
        now = clock()
        if now - last >= period:
            last = now
            log.info("%s: t=%.1f s of %g s, %d cycles", desc, t, max_time, cycles)

    return on_step


def sweep_bar(total: int | None) -> tqdm:
    """A bar of a sweep's jobs (``total=None`` when the sweeper's size is unknown)."""
    fmt = SWEEP_FORMAT if total is not None else SWEEP_FORMAT_UNSIZED
    return tqdm(total=total, desc="sweep", bar_format=fmt, file=sys.stderr, dynamic_ncols=True)

"""Progress bars (tqdm, on stderr): one episode's world time, and a sweep's jobs.

Whether a bar shows is decided by :func:`wanted`: ``progress=true`` forces it,
``progress=false`` hides it, and the default (``null``) shows it when stderr is a terminal.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from tqdm import tqdm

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


@contextmanager
def episode_bar(
    enabled: bool, desc: str, max_time: float
) -> Iterator[Callable[[float, int], None] | None]:
    """A bar of one episode's world time; yields the ``on_step`` hook of ``run_episode``.

    Args:
        enabled: Show the bar (else the hook is ``None``).
        desc: Label of the bar (task and seed).
        max_time: The episode's time limit [s], the bar's total.

    Yields:
        ``on_step(t, cycles)``, or ``None`` when disabled.
    """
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


def sweep_bar(total: int | None) -> tqdm:
    """A bar of a sweep's jobs (``total=None`` when the sweeper's size is unknown)."""
    fmt = SWEEP_FORMAT if total is not None else SWEEP_FORMAT_UNSIZED
    return tqdm(total=total, desc="sweep", bar_format=fmt, file=sys.stderr, dynamic_ncols=True)

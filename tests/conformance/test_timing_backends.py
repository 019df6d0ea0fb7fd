"""Every installed timing-slot backend through the framework's timing suite.

The suite (:mod:`goc_framework.testing.timing`) runs every backend registered under
``goc_framework.timing_solvers``, plus the SQP backend with PIQP as its QP solver; the
``paper`` and ``time_optimal`` checks run on the backends declaring that objective.
"""

from __future__ import annotations

from goc_framework.testing import Backend, installed, registered, timing_suite

BACKENDS: list[str | Backend] = [
    *installed("timing"),
    registered("timing", "sqp", id="sqp-PIQP", optional=True, solver="PIQP"),
]

TestTimingBackends = timing_suite(*BACKENDS)


def test_every_registered_backend_is_in_the_suite() -> None:
    assert {"varpro", "sqp", "toppra"} <= set(installed("timing"))
    entries = {b if isinstance(b, str) else b.entry for b in BACKENDS}
    assert set(installed("timing")) <= entries

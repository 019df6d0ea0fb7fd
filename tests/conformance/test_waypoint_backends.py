"""Every installed waypoint-slot backend through the framework's waypoint suite.

The suite (:mod:`goc_framework.testing.waypoint`) holds each backend, with its default
settings, to reference problems with known answers; a backend registered under
``goc_framework.waypoint_solvers`` is covered by installing it.
"""

from __future__ import annotations

from goc_framework.testing import installed, waypoint_suite

TestWaypointBackends = waypoint_suite(*installed("waypoint"))


def test_builtin_backends_are_registered() -> None:
    assert {"slsqp", "sqp", "ipopt"} <= set(installed("waypoint"))

"""Conformance suites a plugin's own CI runs against its backend, one line per suite.

Each factory returns a pytest test class; bind it to a ``Test*`` name in a test module::

    from goc_framework.testing import waypoint_suite

    TestAuglag = waypoint_suite("auglag")  # the backend registered as ``auglag``
    TestMine = waypoint_suite(factory=lambda: MySolver(tol=1e-8))  # one built in code

The suites: :func:`waypoint_suite`, :func:`timing_suite`, :func:`horizon_suite` (reference
problems with known answers, :mod:`.waypoint_problems`, :mod:`.timing_problems`,
:mod:`.horizon_problems`), :func:`perception_suite`, :func:`segmenter_suite` (a synthetic
scene whose renderer is the oracle, :mod:`.scene`) and :func:`world_suite` (a world's
``reset``, ``step`` and ``disturb`` contract). :func:`installed` lists a slot's registered
names, to run a suite over every installed backend.

This package needs pytest (``pip install 'goc-framework[testing]'``); the rest of
goc-framework does not import it.
"""

from __future__ import annotations

from goc_framework.testing.backends import Backend, installed, registered
from goc_framework.testing.horizon import horizon_suite
from goc_framework.testing.perception import perception_suite
from goc_framework.testing.segmenter import segmenter_suite
from goc_framework.testing.timing import timing_suite
from goc_framework.testing.waypoint import waypoint_suite
from goc_framework.testing.world import world_suite

__all__ = [
    "Backend",
    "horizon_suite",
    "installed",
    "perception_suite",
    "registered",
    "segmenter_suite",
    "timing_suite",
    "waypoint_suite",
    "world_suite",
]

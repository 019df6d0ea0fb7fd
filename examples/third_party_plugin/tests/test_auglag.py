"""This package's solver through goc-framework's waypoint conformance suite.

Run with ``pytest`` once the package is installed (``pip install .``; the suite needs
``goc-framework[testing]``, i.e. pytest): every reference problem with a known answer,
warm starts, deadlines and an infeasible problem, on the solver registered as ``auglag``.
"""

from goc_framework.testing import waypoint_suite

TestAugLag = waypoint_suite("auglag")

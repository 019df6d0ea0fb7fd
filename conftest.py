"""Set-up and fixtures shared by ``tests/`` and ``plugins/*/tests/``.

One BLAS/OpenMP thread per test process (set before anything imports numpy), Hydra on the
framework's configs, and the default solver backends.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import pytest  # noqa: E402
from hydra import initialize_config_dir  # noqa: E402
from hydra.core.global_hydra import GlobalHydra  # noqa: E402

from goc_framework import registry  # noqa: E402
from goc_framework.cli import CONF_DIR  # noqa: E402
from goc_framework.cli.hydra_configs import register_plugin_configs  # noqa: E402


@pytest.fixture(scope="module")
def hydra_configs():
    """Hydra initialised on ``conf/`` with the plugins' configs: ``compose`` works inside."""
    register_plugin_configs([CONF_DIR])
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        yield
    GlobalHydra.instance().clear()


@pytest.fixture
def solvers():
    """The default backend of each slot."""
    return (
        registry.create("waypoint", "slsqp"),
        registry.create("timing", "varpro"),
        registry.create("horizon", "piqp"),
    )

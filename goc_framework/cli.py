"""The ``goc`` command line: ``goc run [Hydra overrides]``.

Errors in the user's input (task files, configuration) print one message and exit with
status 2, without a traceback.
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path
from typing import Any

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
"""Pinned to 1 unless set: threaded BLAS makes these small problems ~10x slower."""

log = logging.getLogger("goc")

CONF_DIR = Path(__file__).resolve().parents[1] / "conf"
USAGE = """usage: goc COMMAND [ARGS]

commands:
  run [overrides]   run one episode (Hydra overrides, e.g. task=block_stacking seed=3;
                    -m for a multirun sweep); outputs go to the Hydra run directory
"""


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``goc`` script."""
    for var in THREAD_VARS:
        os.environ.setdefault(var, "1")
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in {"-h", "--help", "help"}:
        sys.stdout.write(USAGE)
        return 0
    command, rest = args[0], args[1:]
    if command == "run":
        return _run_hydra(rest)
    sys.stderr.write(f"goc: unknown command {command!r}; valid: run\n")
    return 2


def _run_hydra(overrides: list[str]) -> int:
    import hydra

    from goc_framework.errors import GocError
    from goc_framework.run import run_from_config

    @hydra.main(version_base=None, config_path=str(CONF_DIR), config_name="config")
    def _app(cfg: Any) -> None:
        try:
            run_from_config(cfg)
        except GocError as exc:
            sys.stderr.write(f"error: {exc}\n")
            sys.exit(2)

    saved = sys.argv
    sys.argv = ["goc run", *overrides]
    try:
        _app()
    except SystemExit as exc:
        return int(exc.code or 0)
    finally:
        sys.argv = saved
    return 0


if __name__ == "__main__":
    sys.exit(main())

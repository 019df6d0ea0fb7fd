"""``goc view RUN_DIR [--web] [--port N]``: a run's recording in the Rerun viewer.

Imports only the standard library at module level (``goc --help`` reads the docstring of
:func:`view_command`).
"""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

from goc_framework.errors import GocError

FILE_NAME = "run.rrd"
"""The recording a run with ``viz=rerun`` writes (as :mod:`goc_rerun.recorder` names it)."""
WEB_PORT = 9090
"""Default port of the web viewer's HTTP server."""
GRPC_PORT = 9876
"""Default port of the gRPC server the web viewer reads the recording from."""


def recording(run_dir: str | Path) -> Path:
    """The recording of ``run_dir`` (or ``run_dir`` itself when it is an ``.rrd`` file).

    Raises:
        GocError: No such directory, or no ``run.rrd`` in it (naming how to make one).
    """
    path = Path(run_dir)
    if path.is_file() and path.suffix == ".rrd":
        return path.resolve()
    if not path.exists():
        raise GocError(f"goc view: {path}: no such run directory")
    if not path.is_dir():
        raise GocError(f"goc view: {path}: not a run directory or an .rrd file")
    rrd = path / FILE_NAME
    if not rrd.is_file():
        raise GocError(
            f"goc view: {path} has no {FILE_NAME} (record one: goc run viz=rerun ...; "
            "needs the goc-rerun distribution)"
        )
    return rrd.resolve()


def rerun_executable() -> str:
    """The ``rerun`` program beside this Python (the rerun-sdk wheel's), else on ``PATH``.

    Raises:
        GocError: Neither exists.
    """
    beside = Path(sys.executable).with_name("rerun")
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    found = shutil.which("rerun")
    if found is None:
        raise GocError("goc view: no `rerun` program (pip install rerun-sdk==0.41.0)")
    return found


def has_display(env: dict[str, str] | None = None) -> bool:
    """Whether a native viewer can open a window (``DISPLAY`` / ``WAYLAND_DISPLAY``, macOS)."""
    env = dict(os.environ) if env is None else env
    return sys.platform == "darwin" or bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def native_command(rrd: Path, program: str = "rerun") -> list[str]:
    """The command that opens ``rrd`` in the native viewer."""
    return [program, str(rrd)]


def web_command(rrd: Path, program: str, port: int, grpc_port: int) -> list[str]:
    """The command serving ``rrd`` to the web viewer on 127.0.0.1 (no browser is opened)."""
    return [
        program,
        "--serve-web",
        "--bind",
        "127.0.0.1",
        "--web-viewer-port",
        str(port),
        "--port",
        str(grpc_port),
        str(rrd),
    ]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="goc view",
        description="Open a run's recording (RUN_DIR/run.rrd, from goc run viz=rerun) in the "
        "Rerun viewer; without a display, print the command that opens it elsewhere.",
    )
    parser.add_argument("run_dir", help="a run directory holding run.rrd (or an .rrd file)")
    parser.add_argument(
        "--web", action="store_true", help="serve the web viewer on 127.0.0.1 instead"
    )
    parser.add_argument("--port", type=int, default=WEB_PORT, help="web viewer port (--web)")
    parser.add_argument("--grpc-port", type=int, default=GRPC_PORT, help="gRPC port (--web)")
    parser.add_argument(
        "--print",
        dest="print_only",
        action="store_true",
        help="only print the command that opens the recording",
    )
    return parser


def view_command(args: list[str]) -> int:
    """Open a run's recording (run.rrd) in the Rerun viewer (--web: the web viewer)."""
    opts = _parser().parse_args(args)
    rrd = recording(opts.run_dir)
    program = rerun_executable()
    if opts.web:
        cmd = web_command(rrd, program, opts.port, opts.grpc_port)
        sys.stdout.write(
            f"serving {rrd} to the web viewer: open http://127.0.0.1:{opts.port} "
            "(Ctrl-C stops it)\n"
        )
    else:
        cmd = native_command(rrd, program)
        if opts.print_only or not has_display():
            why = "" if opts.print_only else "no display here; "
            sys.stdout.write(
                f"{why}open the recording on a machine with a display (pip install "
                f"rerun-sdk==0.41.0 there, copy the file) with:\n"
                f"  {shlex.join(native_command(rrd))}\n"
                f"or serve it to a browser from here: goc view {shlex.quote(opts.run_dir)} --web\n"
            )
            return 0
    sys.stdout.flush()
    try:
        return subprocess.call(cmd)
    except KeyboardInterrupt:
        return 0

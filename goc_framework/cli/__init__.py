"""The ``goc`` command line: ``goc run [Hydra overrides]``.

Errors in the user's input (task files, configuration) print one message and exit with
status 2, without a traceback. A sweep (``goc run -m``) runs all its jobs whatever some of
them raise; it exits 1 when a job crashed, 2 when jobs failed only on bad input (a swept
``seed=abc``), and lists the failed jobs with their overrides on stderr. A swept value that
Hydra cannot compose (``env=kinematic,nope``) is bad input found before any job runs
(:mod:`goc_framework.cli.bad_input`).

Besides the built-in commands, ``goc NAME`` runs a command that a plugin registers under
the ``goc_framework.commands`` entry-point group (see :mod:`goc_framework.cli.commands`);
``goc record`` comes from goc-bag that way.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from goc_framework.cli import commands
from goc_framework.shipped import shipped_dir

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
"""Pinned to 1 unless set: threaded BLAS makes these small problems ~10x slower."""

log = logging.getLogger("goc")

CONF_DIR = shipped_dir("conf")
"""The primary Hydra config directory (top-level ``conf/``; inside the package in a wheel)."""

USAGE = """usage: goc COMMAND [ARGS]

commands:
  run [overrides]   run one episode (Hydra overrides, e.g. task=block_stacking seed=3;
                    -m for a multirun sweep); outputs go to the Hydra run directory
  plugins [--json]  list every registered plugin by group, with whether it loads
  bench [--scenarios A,B|all] [--seeds N] [--out FILE.json]
                    fixed scenarios, single-threaded; prints cycle-time statistics
  report DIR        aggregate a sweep's metrics.json files in the paper's table layout
                    (DIR/report.md, DIR/report.csv) and plot them (DIR/*.png)
  graph RUN_DIR [--cycle K] [--out FILE.png]
                    draw a run's graph of constraints: completion and assigned agents
                    at its end (or after cycle K); default RUN_DIR/graph.png
  compare --problems FILE solver/SLOT=A,B,... [--out FILE.csv]
                    re-solve the subproblems recorded by `goc run record_problems=true`
                    with each backend and print a table
"""
COMMANDS = ("run", "plugins", "bench", "report", "graph", "compare")
"""The built-in commands (plugins add theirs through ``goc_framework.commands``)."""


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``goc`` script."""
    for var in THREAD_VARS:
        os.environ.setdefault(var, "1")
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in {"-h", "--help", "help"}:
        sys.stdout.write(usage())
        return 0
    command, rest = args[0], args[1:]
    handler: Callable[[list[str]], Any]
    if command in COMMANDS:
        handler = _BUILTIN[command]
    else:
        found = commands.plugin_commands(set(COMMANDS))
        if command not in found:
            missing = commands.not_installed_message(command)
            if missing:
                sys.stderr.write(f"error: {missing}\n")
            else:
                valid = ", ".join([*COMMANDS, *sorted(found)])
                sys.stderr.write(f"goc: unknown command {command!r}; valid: {valid}\n")
            return 2
        try:
            handler = commands.load_command(found[command])
        except commands.CommandLoadError as exc:
            sys.stderr.write(f"error: goc {command}: {exc}\n")
            return 2
    from goc_framework.errors import GocError

    try:
        return int(handler(rest) or 0)
    except GocError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 2


def usage() -> str:
    """``goc --help``: the built-in commands, then those plugins register."""
    lines = commands.help_lines(set(COMMANDS))
    if not lines:
        return USAGE
    head = "\nplugin commands (goc_framework.commands entry points):\n"
    return USAGE + head + "\n".join(lines) + "\n"


def _plugins(args: list[str]) -> int:
    import json

    from goc_framework.cli.plugins_report import plugin_table, render

    parser = argparse.ArgumentParser(prog="goc plugins")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    ns = parser.parse_args(args)
    table = plugin_table()
    sys.stdout.write(json.dumps(table, indent=2) + "\n" if ns.json else render(table))
    return 0


def _report(args: list[str]) -> int:
    from goc_framework.experiments.report import build_report

    parser = argparse.ArgumentParser(prog="goc report")
    parser.add_argument("dir", type=Path, help="a sweep directory (searched recursively)")
    ns = parser.parse_args(args)
    result = build_report(ns.dir)
    for bad in result.unreadable:
        sys.stderr.write(
            f"warning: {bad.path}: unreadable, left out of the report ({bad.reason})\n"
        )
    sys.stdout.write(result.text)
    shown = ", ".join(p.name for p in result.written[:3])
    figures = len(result.written) - 3
    sys.stderr.write(f"goc report: wrote {shown} and {figures} figure(s) into {ns.dir}\n")
    return 0


def _graph(args: list[str]) -> int:
    from goc_framework.experiments.graph_figure import (
        check_image_path,
        draw_graph,
        load_graph,
        run_state,
    )

    parser = argparse.ArgumentParser(prog="goc graph")
    parser.add_argument("run_dir", type=Path, help="a run directory (holding graph.json)")
    parser.add_argument("--cycle", type=int, help="draw the state after this cycle (default: end)")
    parser.add_argument("--out", type=Path, help="PNG file (default: RUN_DIR/graph.png)")
    ns = parser.parse_args(args)
    out = ns.out or ns.run_dir / "graph.png"
    check_image_path(out)  # before any work: a bad --out fails before the graph is read
    graph = load_graph(ns.run_dir)
    state = run_state(graph, ns.run_dir, ns.cycle)
    written = draw_graph(graph, state, out)
    sys.stdout.write(f"{written}\n")
    return 0


def _bench(args: list[str]) -> int:
    from goc_framework.experiments.bench import (
        assignment_gap,
        bench,
        machine,
        seeds_arg,
        select,
    )
    from goc_framework.experiments.metrics import check_out_file

    parser = argparse.ArgumentParser(prog="goc bench")
    parser.add_argument("--scenarios", help="comma-separated scenario names, or all")
    parser.add_argument("--seeds", type=seeds_arg, default=5, help="episodes per scenario (>= 1)")
    parser.add_argument("--out", type=Path, help="write the results as JSON")
    parser.add_argument(
        "--baseline", default="rekep", help="planner for baseline_ratio ('none': skip it)"
    )
    parser.add_argument(
        "--search-workers",
        default="auto",
        choices=("auto", "0", "1"),
        help="GoC-MPC's planner.search_workers (default auto: the search on a second core)",
    )
    parser.add_argument(
        "--assignment-gap",
        action="store_true",
        help="measure each assignment search against exhaustive search instead",
    )
    ns = parser.parse_args(args)
    select(ns.scenarios)  # before any work: unknown names fail with the valid ones listed
    if ns.out is not None:
        check_out_file(ns.out, "JSON")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    info = machine()
    sys.stdout.write(f"machine: {info['cpu']}, {info['cores']} cores, threads {info['threads']}\n")
    if ns.assignment_gap:
        sys.stdout.write(assignment_gap(ns.scenarios, ns.seeds))
    else:
        baseline = None if ns.baseline == "none" else ns.baseline
        workers = ns.search_workers if ns.search_workers == "auto" else int(ns.search_workers)
        sys.stdout.write(bench(ns.scenarios, ns.seeds, ns.out, baseline, workers))
    return 0


def _compare(args: list[str]) -> int:
    from goc_framework.experiments.compare import (
        compare_slot,
        markdown,
        parse_selection,
        write_csv,
    )
    from goc_framework.experiments.metrics import check_out_file
    from goc_framework.experiments.recording import load_problems

    parser = argparse.ArgumentParser(prog="goc compare")
    parser.add_argument("--problems", required=True, type=Path, help="problems.npz of a run")
    parser.add_argument("selection", nargs="+", help="solver/SLOT=NAME[,NAME...]")
    parser.add_argument("--out", type=Path, help="also write the table as CSV")
    ns = parser.parse_args(args)
    selections = [parse_selection(sel) for sel in ns.selection]
    if ns.out:
        check_out_file(ns.out, "CSV")  # before any work: fails before anything prints
    recorded = load_problems(ns.problems)
    rows = []
    for slot, names in selections:
        rows += compare_slot(slot, names, recorded.slot(slot))
    if ns.out:
        write_csv(rows, ns.out)
    sys.stdout.write(markdown(rows))
    return 0


def run_hydra(
    overrides: list[str],
    config_name: str = "config",
    job: Callable[[Any], Any] | None = None,
    prog: str = "goc run",
) -> int:
    """Run a Hydra app on the framework's configs: ``goc run`` and commands built like it.

    The search path holds :data:`CONF_DIR` and every package registered under
    ``goc_framework.configs``, so a plugin's command can name a primary config it ships
    (goc-bag's ``goc record`` uses ``config_name="goc_record"``).

    Args:
        overrides: Hydra command-line arguments (overrides, ``-m``, ``--cfg job``, ...).
        config_name: The primary config.
        job: The task function called with the composed config (default: one ``goc run``
            episode). A :class:`~goc_framework.errors.GocError` it raises in a single run
            exits 2 with its message. A config with a value that does not resolve
            (``seed='${nope}'``, a ``???``) never reaches it: the job is recorded as bad
            input (:func:`~goc_framework.cli.bad_input.check_job`).
        prog: The command's name in Hydra's ``--help`` output.

    Returns:
        The exit status: 2 for a config Hydra cannot compose (an unknown group option or
        key, an override that does not parse, in a sweep also a swept value:
        :func:`composition_error`) or a bad value; a sweep's is 1 when one of its jobs
        crashed, 2 when its jobs failed only on bad input.
    """
    import hydra

    from goc_framework.cli.bad_input import check_job
    from goc_framework.cli.hydra_configs import register_plugin_configs
    from goc_framework.errors import GocError
    from goc_framework.experiments import sweep
    from goc_framework.experiments.run import run_job

    register_plugin_configs([CONF_DIR], lazy=True)
    task_function = job or run_job

    @hydra.main(version_base=None, config_path=str(CONF_DIR), config_name=config_name)
    def _app(cfg: Any) -> None:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        hydra_cfg = HydraConfig.get()
        multirun = hydra_cfg.mode == RunMode.MULTIRUN
        guard = _LogGuard(
            sweep.swept_values(
                [str(o) for o in hydra_cfg.overrides.task], os.environ.get(sweep.SWEPT_ENV)
            )
            if multirun
            else ""
        )
        try:
            problem = check_job(cfg)  # recorded; a sweep counts the job as bad input
            if problem is not None:
                if multirun:
                    return
                raise problem
            task_function(cfg)
            guard.check()
        except GocError as exc:  # a sweep records its jobs' failures; a full disk stops it
            sys.stderr.write(f"error: {exc}\n")
            sys.exit(2)
        finally:
            guard.release()

    saved = sys.argv
    sys.argv = [prog, *overrides]
    sweep.reset()
    try:
        problem = composition_error(overrides, config_name)
        if problem is not None:
            sys.stderr.write(f"error: {problem}\n")
            return 2
        with _EnvironmentErrorsReported():
            _app()
    except SystemExit as exc:
        return int(exc.code or 0)
    finally:
        sys.argv = saved
        sweep.stop_bar()
    return _sweep_status(sweep.last_summary())


class _LogGuard:
    """A job's log handlers: swept values in the lines, and a log file that cannot be written.

    Hydra's file handler (``<run dir>/<job name>.log``) prints a logging traceback on stderr
    for every line it cannot write (a full disk) and the run goes on as if it had. Here the
    first failure is kept, nothing is printed, and :meth:`check` raises it once the job has
    run. In a sweep each line of the job's log gets the job's swept values
    (``[disturbance=knock_out] ...``), so that jobs differing only in them log different lines.

    Args:
        swept: The job's swept values (``""``: none; a single run).
    """

    def __init__(self, swept: str) -> None:
        self.failure: tuple[str, BaseException] | None = None
        self.handlers: list[tuple[logging.Handler, Any]] = []
        self.filter: logging.Filter | None = None
        if swept:
            self.filter = _SweptFilter(swept)
        for handler in logging.getLogger().handlers:
            if self.filter is not None:
                handler.addFilter(self.filter)
            if isinstance(handler, logging.FileHandler):
                self.handlers.append((handler, handler.__dict__.get("handleError")))
                handler.handleError = self._failed(handler)  # type: ignore[assignment]

    def _failed(self, handler: logging.FileHandler) -> Callable[[logging.LogRecord], None]:
        def handle_error(record: logging.LogRecord) -> None:
            exc = sys.exc_info()[1]
            if self.failure is None and exc is not None:
                self.failure = (handler.baseFilename, exc)

        return handle_error

    def check(self) -> None:
        """Raise the first failure of writing the log (a full disk: ``DiskFullError``)."""
        from goc_framework.errors import GocError
        from goc_framework.experiments.metrics import DiskFullError, disk_full

        if self.failure is None:
            return
        path, exc = self.failure
        if disk_full(exc):
            raise DiskFullError(path, exc if isinstance(exc, OSError) else None)
        raise GocError(f"{path}: cannot write the run's log: {exc}")

    def release(self) -> None:
        """Take the filter and the error handlers off again."""
        for handler in logging.getLogger().handlers:
            if self.filter is not None:
                handler.removeFilter(self.filter)
        for handler, own in self.handlers:
            if own is None:
                handler.__dict__.pop("handleError", None)
            else:
                handler.handleError = own  # type: ignore[method-assign]


class _SweptFilter(logging.Filter):
    """Puts a job's swept values before each of its log lines (once per record)."""

    def __init__(self, swept: str) -> None:
        super().__init__()
        self.prefix = f"[{swept}] "

    def filter(self, record: logging.LogRecord) -> bool:
        if not getattr(record, "goc_swept", False):
            record.msg = self.prefix + record.getMessage()
            record.args = None
            record.goc_swept = True
        return True


class _EnvironmentErrorsReported:
    """Around ``hydra.main``: a full disk or too long a name where Hydra writes, exit 2.

    Hydra creates the run directories and writes ``.hydra/*.yaml`` and ``multirun.yaml``
    itself; what it raises there would be its traceback and exit 1. An ``OSError`` of a
    full disk (``ENOSPC``, ``EDQUOT``) or of a name too long (``ENAMETOOLONG``) prints one
    message naming the file and exits 2.
    """

    def __enter__(self) -> None:
        import hydra._internal.utils as hydra_utils

        self.module = hydra_utils
        self.saved = hydra_utils.run_and_report
        original = self.saved

        def run_and_report(func: Any) -> Any:
            def guarded() -> Any:
                try:
                    return func()
                except OSError as exc:
                    message = _environment_message(exc)
                    if message is None:
                        raise
                    sys.stderr.write(f"error: {message}\n")
                    sys.exit(2)

            return original(guarded)

        hydra_utils.run_and_report = run_and_report

    def __exit__(self, *exc: object) -> None:
        self.module.run_and_report = self.saved


def _environment_message(exc: OSError) -> str | None:
    """The message of a full disk or a name too long (``None``: another error)."""
    import errno

    from goc_framework.experiments.metrics import disk_full

    where = exc.filename if exc.filename is not None else "a file of the run"
    if disk_full(exc):
        why = "disk quota exceeded" if exc.errno == errno.EDQUOT else "no space left on device"
        return f"{where}: cannot write it: {why}"
    if exc.errno == errno.ENAMETOOLONG:
        return f"{where}: file name too long (at most 255 bytes a name)"
    return None


HYDRA_ONLY_FLAGS = (
    "help",
    "hydra_help",
    "info",
    "shell_completion",
    "experimental_rerun",
    "config_path",
    "config_dir",
)
"""Hydra flags after which :func:`composition_error` leaves the command line to Hydra."""


MODE_FLAGS = {
    "--run": "run",
    "-m/--multirun": "multirun",
    "--cfg": "cfg",
    "--info": "info",
    "--shell-completion": "shell_completion",
}
"""Hydra's mutually exclusive mode flags -> their attribute in its parsed arguments."""


def composition_error(args: list[str], config_name: str = "config") -> str | None:
    """Hydra's message when the config of ``goc run ARGS`` cannot be composed, else ``None``.

    Composes the config as ``hydra.main`` does next (the same search path: :data:`CONF_DIR`
    and the ``goc_framework.configs`` packages; run or multirun mode as ``-m`` says),
    before any job runs, so that an unknown config-group option or key, or an override that
    does not parse, is bad input (exit 2) instead of Hydra's error (exit 1). Hydra's message
    is kept: for a group option it lists the available ones. In a multirun this checks the
    overrides every job shares, then composes every job of Hydra's basic sweeper
    (:func:`~goc_framework.cli.bad_input.sweep_value_error`): a swept value that does not
    compose (``env=kinematic,nope``) names its job and that job's overrides.

    Args:
        args: Hydra's command-line arguments (flags and overrides).
        config_name: The primary config (``-cn`` takes precedence).

    Returns:
        The message, or ``None`` when the config composes, or when the command line is
        Hydra's to handle: an unknown flag, ``--help``, ``--info``, shell completion,
        ``--experimental-rerun``, or a config path or directory of its own
        (:data:`HYDRA_ONLY_FLAGS`).
    """
    from hydra import initialize_config_dir
    from hydra._internal.utils import get_args_parser
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from hydra.types import RunMode
    from omegaconf.errors import OmegaConfBaseException

    from goc_framework.cli import bad_input
    from goc_framework.cli.bad_input import composition_message
    from goc_framework.cli.run_dirs import output_dir_error

    errors = (HydraException, OmegaConfBaseException, ValueError)  # Hydra's defaults list

    parsed, unknown = get_args_parser().parse_known_args(args)
    modes = [flag for flag, attr in MODE_FLAGS.items() if getattr(parsed, attr, None)]
    if len(modes) > 1:
        together = " and ".join(modes)
        return f"{together} cannot be given together; give one of {', '.join(MODE_FLAGS)}"
    if unknown or any(getattr(parsed, flag, None) for flag in HYDRA_ONLY_FLAGS):
        return None
    mode = RunMode.MULTIRUN if parsed.multirun else RunMode.RUN
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        composer = GlobalHydra.instance().hydra
        assert composer is not None

        def compose(overrides: list[str]) -> Any:
            return composer.compose_config(
                parsed.config_name or config_name,
                overrides,
                run_mode=mode,
                with_log_configuration=False,
            )

        def fails_alone(override: str) -> str | None:
            try:
                compose([override])
            except errors as exc:
                return composition_message(exc, [], lambda _: None)
            return None

        try:
            master = compose(list(parsed.overrides))
        except errors as exc:
            return composition_message(exc, list(parsed.overrides), fails_alone)
        given = list(parsed.overrides)
        if mode == RunMode.RUN:
            return output_dir_error(master, "hydra.run.dir", given, "run directory")
        problem = output_dir_error(master, "hydra.sweep.dir", given, "sweep directory")
        return problem or bad_input.sweep_value_error(composer, master, given)
    return None


def _sweep_status(summary: Any) -> int:
    """Exit status of ``goc run``: 0, or the sweep's when some of its jobs failed.

    Lists every failed job with its error, whether it failed on bad input or crashed, and
    its overrides (:meth:`~goc_framework.experiments.sweep.SweepSummary.describe`).
    """
    if summary is None or not summary.failed:
        return 0
    sys.stderr.write(f"error: {len(summary.failed)} job(s) failed; {summary.text()}\n")
    for m in summary.failed:
        sys.stderr.write(f"  {summary.describe(m)}\n")
    return int(summary.exit_code)


_BUILTIN: dict[str, Callable[[list[str]], int]] = {
    "run": run_hydra,
    "plugins": _plugins,
    "bench": _bench,
    "report": _report,
    "graph": _graph,
    "compare": _compare,
}


if __name__ == "__main__":
    sys.exit(main())

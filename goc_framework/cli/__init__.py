"""The ``goc`` command line: ``goc run [Hydra overrides]``.

Errors in the user's input (task files, configuration) print one message and exit with
status 2, without a traceback. A sweep (``goc run -m``) runs all its jobs whatever some of
them raise; it exits 1 when a job raised, 2 when jobs failed only on bad input, and lists
the failed jobs on stderr.
"""

from __future__ import annotations

import argparse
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
  record [overrides]
                    run one episode like `run` and write it as a ROS 2 bag (MCAP):
                    record.path=FILE.mcap (default <run dir>/run.mcap); needs goc-bag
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
COMMANDS = ("run", "record", "plugins", "compare", "bench", "report", "graph")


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
    if command == "record":
        return _record(rest)
    if command not in COMMANDS:
        sys.stderr.write(f"goc: unknown command {command!r}; valid: {', '.join(COMMANDS)}\n")
        return 2
    from goc_framework.errors import GocError

    try:
        handler = {
            "plugins": _plugins,
            "compare": _compare,
            "bench": _bench,
            "report": _report,
            "graph": _graph,
        }[command]
        return handler(rest)
    except GocError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 2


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
    from goc_framework.experiments.report import report

    parser = argparse.ArgumentParser(prog="goc report")
    parser.add_argument("dir", type=Path, help="a sweep directory (searched recursively)")
    ns = parser.parse_args(args)
    sys.stdout.write(report(ns.dir))
    return 0


def _graph(args: list[str]) -> int:
    from goc_framework.experiments.graph_figure import draw_graph, load_graph, run_state

    parser = argparse.ArgumentParser(prog="goc graph")
    parser.add_argument("run_dir", type=Path, help="a run directory (holding graph.json)")
    parser.add_argument("--cycle", type=int, help="draw the state after this cycle (default: end)")
    parser.add_argument("--out", type=Path, help="PNG file (default: RUN_DIR/graph.png)")
    ns = parser.parse_args(args)
    graph = load_graph(ns.run_dir)
    state = run_state(graph, ns.run_dir, ns.cycle)
    out = draw_graph(graph, state, ns.out or ns.run_dir / "graph.png")
    sys.stdout.write(f"{out}\n")
    return 0


def _bench(args: list[str]) -> int:
    from goc_framework.experiments.bench import assignment_gap, bench, machine

    parser = argparse.ArgumentParser(prog="goc bench")
    parser.add_argument("--scenarios", help="comma-separated scenario names, or all")
    parser.add_argument("--seeds", type=int, default=5, help="episodes per scenario")
    parser.add_argument("--out", type=Path, help="write the results as JSON")
    parser.add_argument(
        "--baseline", default="rekep", help="planner for baseline_ratio ('none': skip it)"
    )
    parser.add_argument(
        "--assignment-gap",
        action="store_true",
        help="measure each assignment search against exhaustive search instead",
    )
    ns = parser.parse_args(args)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    info = machine()
    sys.stdout.write(f"machine: {info['cpu']}, {info['cores']} cores, threads {info['threads']}\n")
    if ns.assignment_gap:
        sys.stdout.write(assignment_gap(ns.scenarios, ns.seeds))
    else:
        baseline = None if ns.baseline == "none" else ns.baseline
        sys.stdout.write(bench(ns.scenarios, ns.seeds, ns.out, baseline))
    return 0


def _compare(args: list[str]) -> int:
    from goc_framework.experiments.compare import compare_slot, markdown, parse_selection, write_csv
    from goc_framework.experiments.recording import load_problems

    parser = argparse.ArgumentParser(prog="goc compare")
    parser.add_argument("--problems", required=True, type=Path, help="problems.pkl.gz of a run")
    parser.add_argument("selection", nargs="+", help="solver/SLOT=NAME[,NAME...]")
    parser.add_argument("--out", type=Path, help="also write the table as CSV")
    ns = parser.parse_args(args)
    data = load_problems(ns.problems)
    rows = []
    for sel in ns.selection:
        slot, names = parse_selection(sel)
        rows += compare_slot(slot, names, data["instances"][slot])
    sys.stdout.write(markdown(rows))
    if ns.out:
        write_csv(rows, ns.out)
    return 0


def _record(overrides: list[str]) -> int:
    """``goc record``: ``goc run`` with the bag writer of the goc-bag plugin."""
    from importlib.util import find_spec

    if find_spec("goc_bag") is None:
        sys.stderr.write(
            "error: goc record needs the goc-bag plugin; "
            "install it: pip install -c constraints.txt -e plugins/goc_bag\n"
        )
        return 2
    from goc_bag.record import record_job

    return _run_hydra(overrides, config_name="goc_record", job=record_job)


def _run_hydra(overrides: list[str], config_name: str = "config", job: Any = None) -> int:
    import hydra

    from goc_framework.cli.hydra_configs import register_plugin_configs
    from goc_framework.errors import GocError
    from goc_framework.experiments import sweep
    from goc_framework.experiments.run import run_job

    register_plugin_configs([CONF_DIR])
    task_function = job or run_job

    @hydra.main(version_base=None, config_path=str(CONF_DIR), config_name=config_name)
    def _app(cfg: Any) -> None:
        try:
            task_function(cfg)
        except GocError as exc:  # only a single run raises: a sweep records its failures
            sys.stderr.write(f"error: {exc}\n")
            sys.exit(2)

    saved = sys.argv
    sys.argv = ["goc run", *overrides]
    sweep.reset()
    try:
        _app()
    except SystemExit as exc:
        return int(exc.code or 0)
    finally:
        sys.argv = saved
        sweep.stop_bar()
    return _sweep_status(sweep.last_summary())


def _sweep_status(summary: Any) -> int:
    """Exit status of ``goc run``: 0, or the sweep's when some of its jobs failed."""
    if summary is None or not summary.failed:
        return 0
    sys.stderr.write(f"error: {len(summary.failed)} job(s) failed; {summary.text()}\n")
    for m in summary.failed:
        sys.stderr.write(f"  job {m['num']}: {m['error']} ({m['dir']}/metrics.json)\n")
    return int(summary.exit_code)


if __name__ == "__main__":
    sys.exit(main())

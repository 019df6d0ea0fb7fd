"""``goc bench``: fixed scenarios, single-threaded, cycle-time statistics per scenario.

A benchmark, not a test: it measures, it asserts nothing. Scenarios run in the kinematic
world with ground-truth perception and the default solver backends; each scenario runs
``seeds`` episodes and pools their cycles. Every figure is given as wall time and as CPU
time of the planner's thread (:attr:`~goc_framework.interfaces.planner.CycleRecord.cpu`),
and also in units of ``u``: the median cycle CPU time of ``block_stacking_3x2`` in the same
run (:data:`UNIT_SCENARIO`; measured on one seed when that scenario is not selected).
``baseline_ratio`` (the ReKep-style baseline's average cycle over ours, measured in the
same run) is ``null`` while no baseline planner is installed.
"""

from __future__ import annotations

import argparse
import functools
import json
import logging
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from goc_framework import registry
from goc_framework.errors import ConfigError, choices
from goc_framework.experiments.episode import run_episode
from goc_framework.experiments.metrics import PERCENTILES, check_out_file, cycle_stats
from goc_framework.model.task_file import load_task
from goc_framework.perception.sources import GroundTruth

log = logging.getLogger(__name__)

SLOTS = ("waypoint", "timing", "horizon")
WAYPOINT = "sqp"


@dataclass(frozen=True)
class Scenario:
    """A named benchmark case: a task, and how long an episode may take [s]."""

    name: str
    task: str
    max_time: float = 120.0


SCENARIOS = {
    s.name: s
    for s in [
        Scenario("block_stacking_3x2", "block_stacking", 60.0),
        Scenario("pick_and_pour", "pick_and_pour", 60.0),
        *(
            Scenario(f"stacking_{n}x{m}", f"multi_stacking_{n}x{m}")
            for m in (2, 3, 4)
            for n in (5, 8, 11)
        ),
        Scenario("stacking_15x4", "multi_stacking_15x4", 180.0),
        Scenario("stacking_20x6", "multi_stacking_20x6", 240.0),
        Scenario("stacking_30x8", "multi_stacking_30x8", 300.0),
        Scenario("stacking_50x10", "multi_stacking_50x10", 400.0),
        Scenario("stacking_100x20", "multi_stacking_100x20", 800.0),
    ]
}
"""Every scenario; the scalability cells of the paper's Table IV and five beyond."""
DEFAULT = ("block_stacking_3x2", "pick_and_pour", "stacking_11x4", "stacking_15x4", "stacking_20x6")
UNIT_SCENARIO = "block_stacking_3x2"
"""The scenario whose median cycle CPU time is the unit ``u`` (``unit_s``)."""
UNIT_STAT = "p50_cycle_cpu_s"
"""The statistic of :data:`UNIT_SCENARIO` that is ``u``."""
UNIT_SEEDS = (0,)
"""The seeds of the short run measuring ``u`` when :data:`UNIT_SCENARIO` is not selected."""
CYCLE_KEYS = tuple(
    f"{stat}_cycle_{clock}"
    for clock in ("s", "cpu_s")
    for stat in ("avg", *(f"p{p}" for p in PERCENTILES), "max")
)
"""The per-scenario cycle figures [s]: wall (``avg_cycle_s`` ... ``max_cycle_s``), then CPU."""


def make_planner(planner: str = "goc_mpc", **options: Any) -> Any:
    """A planner with the default backend of every slot."""
    solvers = {
        "waypoint_solver": registry.create("waypoint", WAYPOINT),
        "timing_solver": registry.create("timing", "varpro"),
        "horizon_solver": registry.create("horizon", "piqp"),
    }
    return registry.create("planner", planner, **solvers, **options)


def run_scenario(
    scenario: Scenario,
    seeds: Sequence[int],
    planner_factory: Callable[[], Any] = make_planner,
    on_episode: Callable[[Any], None] | None = None,
) -> dict[str, Any]:
    """Run ``scenario`` for each seed and summarise the pooled cycles.

    Returns:
        The scenario's row: ``name``, ``objects``, ``agents``, ``planner``, ``success``
        (fraction), ``successes``, ``seeds``, ``cycles``, the cycle figures of
        :data:`CYCLE_KEYS` and ``median_cycle_s`` (= ``p50_cycle_s``) [s],
        ``subproblems`` and ``subproblems_cpu`` (per slot, the median over the cycles that
        ran it, wall and CPU [s]), ``max_reset_s`` and ``max_reset_cpu_s`` (the longest
        planner ``reset`` of the seeds, wall and CPU [s]: GoC-MPC's first plan with a cycle
        budget), ``first_command_s`` and ``first_command_cpu_s`` (the longest time from the
        first observation to the first command: ``reset`` and the first cycle [s]),
        ``budget_s`` (the planner's ``cycle_budget`` [s], ``None`` without one),
        ``max_cycle_cpu_over_budget`` (``max_cycle_cpu_s / budget_s``, ``None`` without a
        budget), ``baseline_ratio`` and ``baseline_cpu_ratio`` (``None``; :func:`bench`
        sets them).
    """
    task = load_task(scenario.task)
    planner_name = "goc_mpc"
    totals: list[float] = []
    cpu_totals: list[float] = []
    subs: dict[str, list[float]] = {s: [] for s in SLOTS}
    cpu_subs: dict[str, list[float]] = {s: [] for s in SLOTS}
    successes = 0
    resets: list[tuple[float, float]] = []
    firsts: list[tuple[float, float]] = []
    budget: float | None = None
    workers = 0
    for seed in seeds:
        planner = planner_factory()
        planner_name = getattr(planner, "name", planner_name)
        options = getattr(planner, "options", None)
        budget = getattr(options, "cycle_budget", None)
        workers = int(getattr(options, "workers", 0))
        world = registry.create("env", "kinematic")
        result = run_episode(world, GroundTruth(), planner, task, seed, scenario.max_time)
        successes += bool(result.metrics["success"])
        metrics = result.metrics
        resets.append((metrics["planner_reset_s"], metrics["planner_reset_cpu_s"]))
        first = result.records[0] if result.records else None
        firsts.append(
            (
                resets[-1][0] + (first.times.get("total", 0.0) if first else 0.0),
                resets[-1][1] + (first.cpu.get("total", 0.0) if first else 0.0),
            )
        )
        for r in result.records:
            totals.append(r.times.get("total", 0.0))
            cpu_totals.append(r.cpu.get("total", 0.0))
            for s in SLOTS:
                if s in r.times:
                    subs[s].append(r.times[s])
                if s in r.cpu:
                    cpu_subs[s].append(r.cpu[s])
        if on_episode:
            on_episode(planner)
        log.info("%s seed %d: success=%s", scenario.name, seed, result.metrics["success"])
    t = np.array(totals)
    wall, cpu = cycle_stats(t, "s"), cycle_stats(np.array(cpu_totals), "cpu_s")
    return {
        "name": scenario.name,
        "objects": sum(1 for k in task.keypoints.values() if k.object is not None),
        "agents": task.num_agents,
        "planner": planner_name,
        "success": successes / len(seeds),
        "successes": successes,
        "seeds": len(seeds),
        "cycles": len(t),
        "avg_cycle_s": wall["avg_cycle_s"],
        "median_cycle_s": wall["p50_cycle_s"],
        **wall,
        **cpu,
        "subproblems": _medians(subs),
        "subproblems_cpu": _medians(cpu_subs),
        "max_reset_s": max(r[0] for r in resets),
        "max_reset_cpu_s": max(r[1] for r in resets),
        "first_command_s": max(f[0] for f in firsts),
        "first_command_cpu_s": max(f[1] for f in firsts),
        "budget_s": budget,
        "max_cycle_cpu_over_budget": cpu["max_cycle_cpu_s"] / budget if budget else None,
        "search_workers": workers,
        "baseline_ratio": None,
        "baseline_cpu_ratio": None,
    }


def workers_line(rows: Sequence[dict[str, Any]]) -> str:
    """Which scenarios ran their assignment search in a worker process (another core)."""
    names = [r["name"] for r in rows if r.get("search_workers")]
    if not names:
        return "search workers: none (every search in the control thread's cycles)\n\n"
    every = len(names) == len(rows)
    which = "every scenario" if every else ", ".join(names)
    return (
        f"search workers: 1 in {which} (the assignment search on a second core; "
        "the CPU figures are the control thread's)\n\n"
    )


def _medians(samples: dict[str, list[float]]) -> dict[str, float]:
    """Per slot, the median of its samples (0 for none) [s]."""
    return {s: float(np.median(v)) if v else 0.0 for s, v in samples.items()}


def machine() -> dict[str, Any]:
    """What the figures were measured on."""
    import os

    return {
        "cpu": _cpu_name(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "threads": {v: os.environ.get(v) for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")},
    }


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def table(rows: Sequence[dict[str, Any]], unit_s: float | None = None) -> str:
    """The results as a Markdown table: in ms, or in units of ``unit_s`` when given.

    Args:
        rows: Rows of :func:`run_scenario` (with ``baseline_ratio`` and, when a baseline
            ran, ``baseline_cpu_ratio``).
        unit_s: The unit ``u`` [s]; ``None`` gives milliseconds. A unit that is not a
            positive number gives ``n/a`` cells.

    Returns:
        One line per scenario: success, the wall then the CPU cycle figures (avg, p50,
        p95, p99, max), the per-slot medians (wall, then CPU), the first command's CPU time
        (``reset`` and the first cycle), the largest cycle's CPU time over the planner's
        budget, and the baseline's ratios (average cycle over ours, wall then CPU).
    """
    unit = "ms" if unit_s is None else "u"
    figures = [f"{stat} {unit}" for stat in ("avg", *(f"p{p}" for p in PERCENTILES), "max")]
    head = [
        "scenario",
        "objects",
        "agents",
        "success",
        *figures,
        *(f"CPU {f}" for f in figures),
        *(f"{s} {unit}" for s in SLOTS),
        *(f"{s} CPU {unit}" for s in SLOTS),
        f"first command CPU {unit}",
        "max CPU / budget",
        "baseline ratio",
        "baseline CPU ratio",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [
            r["name"],
            str(r["objects"]),
            str(r["agents"]),
            f"{r['successes']}/{r['seeds']}",
            *(_in_unit(r[k], unit_s, 1) for k in CYCLE_KEYS),
            *(_in_unit(r["subproblems"][s], unit_s, 2) for s in SLOTS),
            *(_in_unit(r.get("subproblems_cpu", {}).get(s), unit_s, 2) for s in SLOTS),
            _in_unit(r.get("first_command_cpu_s"), unit_s, 1),
            _fraction(r.get("max_cycle_cpu_over_budget")),
            *(_ratio(r.get(k)) for k in ("baseline_ratio", "baseline_cpu_ratio")),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _in_unit(seconds: float | None, unit_s: float | None, digits: int) -> str:
    """``seconds`` in ms (``unit_s`` None, ``digits`` decimals) or in units of ``unit_s``."""
    if seconds is None:
        return "n/a"
    if unit_s is None:
        return f"{1e3 * seconds:.{digits}f}"
    if not unit_s > 0:
        return "n/a"
    return f"{seconds / unit_s:.2f}"


def _ratio(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.1f}"


def _fraction(value: float | None) -> str:
    """A ratio to the budget, two decimals (``n/a`` without a budget)."""
    return "n/a" if value is None else f"{value:.2f}"


def unit_line(unit: dict[str, Any]) -> str:
    """The line saying what ``u`` is in this run (``unit`` as in the ``--out`` JSON)."""
    seconds = unit["unit_s"]
    value = "n/a" if seconds is None else f"{1e3 * seconds:.3f} ms"
    return (
        f"u = {value}: median cycle CPU time of {unit['scenario']} in this run "
        f"({unit['seeds']} seed{'s' if unit['seeds'] != 1 else ''})\n"
    )


def _unit(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """``u`` from the row of :data:`UNIT_SCENARIO`, or from a short run of it when absent."""
    row = next((r for r in rows if r["name"] == UNIT_SCENARIO), None)
    if row is None:
        row = run_scenario(SCENARIOS[UNIT_SCENARIO], UNIT_SEEDS)
        log.info("unit: %s over %d seed(s)", UNIT_SCENARIO, len(UNIT_SEEDS))
    seconds = row[UNIT_STAT]
    return {
        "unit_s": float(seconds) if seconds > 0 else None,
        "scenario": UNIT_SCENARIO,
        "statistic": UNIT_STAT,
        "seeds": row["seeds"],
    }


def select(names: str | None) -> list[Scenario]:
    """Scenarios by comma-separated names (``all`` for every one)."""
    if not names:
        return [SCENARIOS[n] for n in DEFAULT]
    if names == "all":
        return list(SCENARIOS.values())
    out = []
    for n in names.split(","):
        if n not in SCENARIOS:
            raise ConfigError(f"unknown scenario {n!r}; valid: all, {choices(SCENARIOS)}")
        out.append(SCENARIOS[n])
    return out


def seeds_arg(text: str) -> int:
    """``--seeds``: an integer >= 1 (an argparse ``type``).

    Raises:
        argparse.ArgumentTypeError: Anything else (argparse prints it and exits 2).
    """
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def check_seeds(seeds: int) -> None:
    """Raise unless ``seeds`` is a number of episodes (an integer >= 1).

    Raises:
        ConfigError: It is not.
    """
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ConfigError(f"--seeds must be an integer >= 1, got {seeds!r}")


def bench(
    names: str | None,
    seeds: int,
    out: Path | None,
    baseline: str | None = "rekep",
    search_workers: int | str = "auto",
) -> str:
    """Run the selected scenarios and return the tables (and write JSON to ``out``).

    The unit ``u`` is the median cycle CPU time of :data:`UNIT_SCENARIO` in this run: of
    its row when it is selected, else of a short run of it (:data:`UNIT_SEEDS`, GoC-MPC
    only) after the selected scenarios.

    Args:
        names: Comma-separated scenario names, ``all``, or ``None`` for the default set.
        seeds: Episodes per scenario.
        out: Where to write the JSON results, if given: ``unit_s`` (``u`` [s], ``null``
            when it is not positive), ``unit`` (what it was measured on: ``scenario``,
            ``statistic``, ``seeds``), ``machine`` and
            ``scenarios`` (the rows of :func:`run_scenario`; with a baseline also
            ``baseline``: its ``planner``, ``success`` and wall and CPU ``avg_cycle`` and
            ``max_cycle`` figures).
        baseline: Planner whose average cycle over ours is ``baseline_ratio`` (wall) and
            ``baseline_cpu_ratio`` (CPU), measured on the same scenarios and seeds in this
            run; ``None`` (or not installed): no ratios.
        search_workers: GoC-MPC's ``planner.search_workers`` (``"auto"``: the assignment
            search in a worker process where there is a second core; the CPU figures are
            the control thread's).

    Returns:
        The line saying what ``u`` is, the table in ms and the same table in units of ``u``
        (:func:`table`).

    Raises:
        ConfigError: An unknown scenario, ``seeds`` < 1, or an ``out`` that cannot be the
            JSON file (all checked before any episode runs).
    """
    scenarios = select(names)
    check_seeds(seeds)
    if out is not None:
        check_out_file(out, "JSON")
    if baseline is not None and baseline not in registry.available("planner"):
        log.info("baseline planner %r is not installed: no baseline ratio", baseline)
        baseline = None
    rows = []
    t0 = time.perf_counter()
    for sc in scenarios:
        ours = functools.partial(make_planner, search_workers=search_workers)
        row = run_scenario(sc, range(seeds), ours)
        if baseline is not None:
            base = run_scenario(sc, range(seeds), functools.partial(make_planner, baseline))
            row["baseline_ratio"] = base["avg_cycle_s"] / row["avg_cycle_s"]
            row["baseline_cpu_ratio"] = (
                base["avg_cycle_cpu_s"] / row["avg_cycle_cpu_s"]
                if row["avg_cycle_cpu_s"] > 0
                else None
            )
            row["baseline"] = {
                k: base[k]
                for k in (
                    "planner",
                    "success",
                    "avg_cycle_s",
                    "max_cycle_s",
                    "avg_cycle_cpu_s",
                    "max_cycle_cpu_s",
                )
            }
        rows.append(row)
        log.info("%s done (%.0f s so far)", sc.name, time.perf_counter() - t0)
    unit = _unit(rows)
    if out is not None:
        about = {k: v for k, v in unit.items() if k != "unit_s"}
        data = {"unit_s": unit["unit_s"], "unit": about, "machine": machine(), "scenarios": rows}
        out.write_text(json.dumps(data, indent=2) + "\n")
    return (
        unit_line(unit)
        + "\n"
        + workers_line(rows)
        + table(rows)
        + "\nIn units of u:\n\n"
        + table(rows, unit["unit_s"] if unit["unit_s"] is not None else 0.0)
    )


__all__ = [
    "CYCLE_KEYS",
    "UNIT_SCENARIO",
    "Scenario",
    "bench",
    "check_seeds",
    "run_scenario",
    "seeds_arg",
    "select",
    "table",
    "unit_line",
]


GAP_SCENARIOS = (
    "block_stacking_3x2",
    "stacking_5x2",
    "stacking_5x3",
    "stacking_8x2",
    "stacking_5x4",
)
"""Scenarios where exhaustive assignment search is tractable (``M ** K <= 1024`` at the start)."""


def assignment_gap(names: str | None, seeds: int, tolerance: float = 0.01) -> str:
    """Compare every assignment search of the runs against exhaustive search.

    Runs with ``planner.cycle_budget=null`` (the search measured, not how it is spread over
    cycles). At each search the cycle makes, the same context is also solved by the ``exhaustive``
    strategy (every feasible assignment's NLP, no hysteresis); the gap is
    ``(score_chosen - score_best) / score_best`` with the score of
    :func:`goc_framework.planning.assignment.search.score`.

    Returns:
        A Markdown table: searches, the fraction within ``tolerance``, median and max gap.

    Raises:
        ConfigError: An unknown scenario, or ``seeds`` < 1.
    """
    scenarios = select(names or ",".join(GAP_SCENARIOS))
    check_seeds(seeds)
    lines = [
        "| scenario | searches | within 1% | median gap | max gap |",
        "|---|---|---|---|---|",
    ]
    for sc in scenarios:
        gaps: list[float] = []
        run_scenario(sc, range(seeds), functools.partial(_probe, gaps))
        g = np.array(gaps) if gaps else np.zeros(1)
        lines.append(
            f"| {sc.name} | {len(gaps)} | {np.mean(g <= tolerance):.1%} | "
            f"{np.median(g):.2e} | {g.max():.2e} |"
        )
    return "\n".join(lines) + "\n"


def _probe(gaps: list[float]) -> _GapProbe:
    # no budget: every search (the first included) runs in the cycle that starts it, on
    # that cycle's data, where exhaustive search can be run on the same context
    return _GapProbe(make_planner(cycle_budget=None), gaps)


class _GapProbe:
    """Wraps a GoC-MPC planner and measures each search against exhaustive search."""

    def __init__(self, planner: Any, gaps: list[float]) -> None:
        self.planner, self.gaps = planner, gaps

    def __getattr__(self, name: str) -> Any:
        return getattr(self.planner, name)

    def reset(self, task: Any, obs: Any) -> None:
        self.planner.reset(task, obs)
        self.planner.mpc.on_search = self._measure

    def step(self, obs: Any) -> Any:
        return self.planner.step(obs)

    @property
    def done(self) -> bool:
        return self.planner.done

    def _measure(self, ctx: Any, incumbent: Any, warm: Any, chosen: Any) -> None:
        from goc_framework.planning.assignment.search import SearchOptions, score, search

        mpc = self.planner.mpc
        opts = SearchOptions("exhaustive", balance=mpc.search_options.balance, hysteresis=0.0)
        best, _ = search(ctx, mpc.waypoint_solver, incumbent, warm, opts)
        if best is None or chosen is None:
            return
        ref = score(best, opts.balance)
        self.gaps.append(max(0.0, (score(chosen, opts.balance) - ref) / max(ref, 1e-9)))

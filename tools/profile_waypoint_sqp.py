#!/usr/bin/env python3
"""Profile the waypoint SQP (``goc_solvers.waypoint_sqp``) on real waypoint problems.

The problems are the ones the planner gives its waypoint solver: the script runs the
default planner in the kinematic world (ground-truth perception) through ``reset`` and a
few cycles of each scenario of ``goc bench`` (:data:`goc_framework.experiments.bench.SCENARIOS`)
with a tap on the waypoint slot that keeps a copy of every problem and start it is given.
Captured problems are cached (``--cache``): a scenario's capture costs its whole first plan.

For the first solve of the first plan (``cold``: the heuristic start, often an infeasible
linearisation, so elastic iterations) and the last solve of the last cycle (``warm``: the
re-solve of the incumbent from the previous cycle's waypoints) it reports, in CPU time of
the thread (``time.thread_time``; run it with ``OMP_NUM_THREADS=1``):

- ``build``: one ``_Model`` (rows, Jacobian structure, affine part, objective incidence),
- ``jacobian``: one refresh of the rows and the Jacobian (``rows_and_jacobian``),
- ``hessian``: one objective Hessian ``H_f`` (``objective_hessian``),
- ``qp``: one QP of the first iteration (the elastic one when the linearisation is
  infeasible), including the matrices handed to the QP solver,
- ``P = H_f + C``: the QP Hessian with a dense curvature model ``C`` (as ``C_k`` is after
  a few BFGS updates), and its upper triangle as the CSC matrix PIQP's sparse solver reads,
- ``solve``: the whole solve, and the per-call share of every instrumented function in it
  (calls, total and mean time; ``per iteration`` is the whole solve over its iterations),

each the minimum over ``--repeats`` runs (one run of a whole solve above 1 s), and the
solve's status, iterations, QP solves and elastic steps. ``--cprofile`` adds the top of a
cProfile of the cold solve. ``--curvature-probe`` (sparse model only) solves the QPs of the
last iteration with ``C_k`` dense and with ``C_k`` cut to the pattern of ``J' J + H_f``, the
pattern a structured (block-sparse) curvature model would have. ``--module FILE`` profiles
another version of ``waypoint_sqp.py`` (an A/B comparison on the same cached problems);
``--hessian NAME`` the solver's ``hessian`` model (``structured``, ``partitioned`` or
``bfgs``) in the solves.

Usage::

    OMP_NUM_THREADS=1 python tools/profile_waypoint_sqp.py \
        [--scenarios stacking_50x10,stacking_100x20] [--cycles 2] [--repeats 5] \
        [--cache /tmp/goc_sqp_profile] [--cprofile] [--curvature-probe] \
        [--module OLD_waypoint_sqp.py] [--hessian structured] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import copy
import cProfile
import functools
import importlib.util
import io
import json
import os
import pickle
import platform
import pstats
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import scipy.sparse as sp
from goc_solvers import waypoint_sqp

from goc_framework import registry
from goc_framework.experiments.bench import SCENARIOS, machine
from goc_framework.model.graph import with_workspaces
from goc_framework.model.task_file import load_task
from goc_framework.perception.sources import GroundTruth
from goc_framework.planning.problems.waypoint import WaypointProblem
from goc_framework.planning.slots import WaypointSolution, WaypointSolver

Captured = list[tuple[str, WaypointProblem, np.ndarray]]
"""``(where, problem, w0)`` per solve the planner asked for (``where``: reset or cycle i)."""


class _Tap(WaypointSolver):
    """A waypoint solver that keeps a copy of every problem and start, then solves them."""

    name = "sqp"

    def __init__(self, inner: WaypointSolver) -> None:
        self.inner = inner
        self.where = "reset"
        self.calls: Captured = []

    def _keep(self, problem: WaypointProblem, w0: np.ndarray) -> None:
        self.calls.append((self.where, copy.deepcopy(problem), np.array(w0, dtype=float)))

    def solve(self, problem: WaypointProblem, w0: np.ndarray) -> WaypointSolution:
        """Keep, then solve."""
        self._keep(problem, w0)
        return self.inner.solve(problem, w0)

    def solve_until(
        self, problem: WaypointProblem, w0: np.ndarray, deadline: float
    ) -> WaypointSolution:
        """Keep, then solve until ``deadline``."""
        self._keep(problem, w0)
        return self.inner.solve_until(problem, w0, deadline)


def capture(scenario: str, cycles: int) -> Captured:
    """The waypoint solves of ``reset`` and ``cycles`` cycles of one scenario (seed 0)."""
    tap = _Tap(registry.create("waypoint", "sqp"))
    planner = registry.create(
        "planner",
        "goc_mpc",
        waypoint_solver=tap,
        timing_solver=registry.create("timing", "varpro"),
        horizon_solver=registry.create("horizon", "piqp"),
    )
    task = load_task(SCENARIOS[scenario].task)
    world = registry.create("env", "kinematic")
    perception = GroundTruth()
    obs = world.reset(task, 0)
    perception.reset(task)
    obs = perception.observe(obs)
    planner.adopt_margins(world.margins)
    planner.reset(with_workspaces(task, world.workspaces), obs)
    for i in range(cycles):
        tap.where = f"cycle {i}"
        out = planner.step(obs)
        obs = perception.observe(world.step(out.command))
    return tap.calls


def load_or_capture(scenario: str, cycles: int, cache: Path | None) -> Captured:
    """:func:`capture`, through a pickle in ``cache`` when given."""
    path = cache / f"{scenario}_c{cycles}.pkl" if cache is not None else None
    if path is not None and path.exists():
        with path.open("rb") as fh:
            calls: Captured = pickle.load(fh)
        return calls
    calls = capture(scenario, cycles)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("wb") as fh:
            pickle.dump(calls, fh)
    return calls


class _Timers:
    """Accumulated CPU time and calls per instrumented function."""

    def __init__(self) -> None:
        self.total: dict[str, float] = {}
        self.calls: dict[str, int] = {}

    def wrap(self, key: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` timed under ``key``."""

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                self.total[key] = self.total.get(key, 0.0) + time.thread_time() - t0
                self.calls[key] = self.calls.get(key, 0) + 1

        return timed


INSTRUMENTED = [
    ("build", "_Model", "__init__"),
    ("rows", "_Model", "rows"),
    ("jacobian", "_Model", "rows_and_jacobian"),
    ("hessian", "_Model", "objective_hessian"),
    ("p_assembly", "_Model", "plus_objective_hessian"),
    ("p_upper", "_Sym", "upper"),
    ("jac_qp", "_Iterate", "jac_qp"),
    ("qp", "_PiqpQp", "solve"),
    ("elastic", "SqpWaypointSolver", "_elastic"),
    ("line_search", "SqpWaypointSolver", "_line_search"),
    ("curvature", "SqpWaypointSolver", "_update"),
    ("p_partitioned", "_Partition", "hessian"),
    ("curvature_part", "_Partition", "update"),
]
"""``(key, class, attribute)`` of the functions whose share of a solve is reported (those
that the installed version of the module has)."""


@contextmanager
def instrumented() -> Iterator[_Timers]:
    """The SQP's functions timed while the context is open."""
    timers = _Timers()
    saved = []
    for key, owner_name, attr in INSTRUMENTED:
        owner = getattr(waypoint_sqp, owner_name, None)
        if owner is None or attr not in owner.__dict__:
            continue
        raw = owner.__dict__[attr]
        saved.append((owner, attr, raw))
        if isinstance(raw, staticmethod):
            setattr(owner, attr, staticmethod(timers.wrap(key, raw.__func__)))
        else:
            setattr(owner, attr, timers.wrap(key, raw))
    try:
        yield timers
    finally:
        for owner, attr, raw in saved:
            setattr(owner, attr, raw)


def best(fn: Callable[[], Any], repeats: int) -> float:
    """Minimum CPU time of ``fn()`` over ``repeats`` runs [s]."""
    times = []
    for _ in range(repeats):
        t0 = time.thread_time()
        fn()
        times.append(time.thread_time() - t0)
    return min(times)


def first_qp(solver: Any, problem: WaypointProblem, w0: np.ndarray) -> float:
    """CPU time of the first QP of a solve from ``w0`` (elastic when that one is) [s]."""
    with instrumented() as timers:
        limited = waypoint_sqp.SqpWaypointSolver(max_iter=1, hessian=solver.hessian)
        limited._qp = solver._qp
        limited.solve(problem, w0)
    return timers.total.get("qp", 0.0) / max(timers.calls.get("qp", 1), 1)


def profile_solve(
    problem: WaypointProblem, w0: np.ndarray, repeats: int, hessian: str = "structured"
) -> dict[str, Any]:
    """The figures of one problem from one start (see the module's docstring)."""
    solver = waypoint_sqp.SqpWaypointSolver(hessian=hessian)
    w = waypoint_sqp._start(problem, w0)
    model = waypoint_sqp._Model(problem, w)
    out: dict[str, Any] = {"n": problem.n, "m": problem.m}
    out["build_s"] = best(lambda: waypoint_sqp._Model(problem, w), repeats)
    out["jacobian_s"] = best(lambda: model.rows_and_jacobian(w), repeats)
    out["hessian_s"] = best(lambda: model.objective_hessian(w), repeats)
    out["qp_s"] = min(first_qp(solver, problem, w0) for _ in range(repeats))
    rng = np.random.default_rng(0)
    vecs = rng.normal(size=(problem.n, 4))
    curv = 1e-6 * np.eye(problem.n) + vecs @ vecs.T  # a dense curvature model, as C_k
    out["p_assembly_s"], out["p_upper_s"] = _p_costs(model, w, curv, repeats)
    t0 = time.thread_time()
    sol = solver.solve(problem, w0)
    times = [time.thread_time() - t0]
    if times[0] < 1.0 and repeats > 1:
        times.append(best(lambda: solver.solve(problem, w0), repeats - 1))
    out["solve_s"] = min(times)
    with instrumented() as timers:
        t0 = time.thread_time()
        solver.solve(problem, w0)
        total = time.thread_time() - t0
    out["status"] = sol.info.get("status")
    out["success"] = sol.success
    out["iterations"] = sol.iterations
    out["qp_solves"] = sol.info.get("qp_solves")
    out["elastic_steps"] = sol.info.get("elastic_steps")
    out["objective"] = sol.objective
    out["violation"] = sol.violation
    out["per_iteration_s"] = total / max(sol.iterations, 1)
    out["breakdown"] = {
        k: {"calls": timers.calls[k], "total_s": v, "mean_s": v / timers.calls[k]}
        for k, v in timers.total.items()
    }
    return out


def _p_costs(model: Any, w: np.ndarray, curv: np.ndarray, repeats: int) -> tuple[float, float]:
    """CPU times of ``P = H_f + C`` (dense ``C``) and of its upper triangle in CSC [s].

    With the dense model (before the sparse one) they are ``objective_hessian(w) + C`` and
    ``csc_matrix(np.triu(P))``.
    """
    if hasattr(model, "plus_objective_hessian"):
        sym = waypoint_sqp._Sym
        p = model.plus_objective_hessian(w, curv)
        return (
            best(lambda: model.plus_objective_hessian(w, curv), repeats),
            best(lambda: sym(p).upper(len(w)), repeats),
        )
    p = model.objective_hessian(w) + curv
    return (
        best(lambda: model.objective_hessian(w) + curv, repeats),
        best(lambda: sp.csc_matrix(np.triu(p)), repeats),
    )


def curvature_probe(problem: WaypointProblem, w0: np.ndarray, repeats: int) -> dict[str, Any]:
    """The QPs of the last iteration of a solve with the dense ``C_k`` and a block-sparse one.

    Runs the solve, keeps the iterate and the curvature model of the last BFGS update, and
    solves the QP (and the elastic QP) there with ``P = H_f + C_k`` (dense) and with ``C_k``
    restricted to the pattern of ``J' J`` and ``H_f`` (where the Hessians of the rows and of
    the objective can be nonzero: a structured curvature model would have that pattern).
    Needs the sparse model.
    """
    kept: dict[str, Any] = {}
    raw = waypoint_sqp.SqpWaypointSolver.__dict__["_update"].__func__

    def keep(curv: Any, cur: Any, new: Any, lam: Any, structured: bool) -> Any:
        out = raw(curv, cur, new, lam, structured)
        kept.update(curv=out, it=new)
        return out

    waypoint_sqp.SqpWaypointSolver._update = staticmethod(keep)  # type: ignore[method-assign]
    try:
        waypoint_sqp.SqpWaypointSolver().solve(problem, w0)
    finally:
        waypoint_sqp.SqpWaypointSolver._update = staticmethod(raw)  # type: ignore[method-assign]
    if "curv" not in kept:
        return {}
    it = kept["it"]
    w = it.w
    model = waypoint_sqp._Model(problem, w)
    jac = it.jac
    pattern = (abs(jac).T @ abs(jac)) + abs(model.objective_hessian(w)) + sp.identity(problem.n)
    pattern = pattern.tocoo()
    block = np.zeros_like(kept["curv"])
    block[pattern.row, pattern.col] = kept["curv"][pattern.row, pattern.col]
    solver = waypoint_sqp.SqpWaypointSolver()
    lo = np.maximum(problem.lower - w, -waypoint_sqp._MAX_STEP)
    hi = np.minimum(problem.upper - w, waypoint_sqp._MAX_STEP)
    out: dict[str, Any] = {"n": problem.n, "m": problem.m}
    for label, curv in (("dense", kept["curv"]), ("block", block)):
        sym = waypoint_sqp._Sym(model.plus_objective_hessian(w, curv))
        upper = sym.upper(problem.n)
        normal = best(
            functools.partial(solver._qp.solve, sym, it.grad, it.jac_qp(), -it.g, lo, hi), repeats
        )
        elastic = best(functools.partial(solver._elastic, sym, it, 1e3, lo, hi), repeats)
        out[label] = {"p_upper_nnz": int(upper.nnz), "qp_s": normal, "elastic_qp_s": elastic}
    return out


def cprofile_top(
    problem: WaypointProblem, w0: np.ndarray, lines: int = 25, hessian: str = "structured"
) -> str:
    """The top of a cProfile of one solve, by total and by cumulative time."""
    solver = waypoint_sqp.SqpWaypointSolver(hessian=hessian)
    prof = cProfile.Profile(time.thread_time)
    prof.enable()
    solver.solve(problem, w0)
    prof.disable()
    text = io.StringIO()
    stats = pstats.Stats(prof, stream=text)
    stats.sort_stats("tottime").print_stats(lines)
    stats.sort_stats("cumulative").print_stats(lines)
    return text.getvalue()


def _ms(seconds: float) -> str:
    return f"{1e3 * seconds:9.3f}"


def report(name: str, where: str, fig: dict[str, Any]) -> str:
    """One problem's figures as text [ms]."""
    lines = [
        f"== {name} {where}: n={fig['n']} m={fig['m']} status={fig['status']} "
        f"success={fig['success']} iterations={fig['iterations']} qp_solves={fig['qp_solves']} "
        f"elastic_steps={fig['elastic_steps']} objective={fig['objective']:.9g} "
        f"violation={fig['violation']:.3g}",
        f"   build {_ms(fig['build_s'])} ms | jacobian {_ms(fig['jacobian_s'])} ms | "
        f"hessian {_ms(fig['hessian_s'])} ms | first qp {_ms(fig['qp_s'])} ms",
        f"   P = H_f + C (dense C) {_ms(fig['p_assembly_s'])} ms | its upper triangle "
        f"(CSC) {_ms(fig['p_upper_s'])} ms",
        f"   whole solve {_ms(fig['solve_s'])} ms | per iteration {_ms(fig['per_iteration_s'])} ms",
    ]
    for key, b in sorted(fig["breakdown"].items(), key=lambda kv: -kv[1]["total_s"]):
        lines.append(
            f"     {key:12s} calls {b['calls']:4d} total {_ms(b['total_s'])} ms "
            f"mean {_ms(b['mean_s'])} ms"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", default="stacking_50x10,stacking_100x20")
    parser.add_argument("--cycles", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--cache", type=Path, default=Path("/tmp/goc_sqp_profile"))
    parser.add_argument("--no-cache", action="store_true")
    parser.add_argument("--cprofile", action="store_true")
    parser.add_argument("--curvature-probe", action="store_true")
    parser.add_argument("--out", type=Path)
    parser.add_argument("--hessian", default="structured", help="the solver's hessian model")
    parser.add_argument(
        "--module",
        type=Path,
        help="profile this copy of waypoint_sqp.py instead of the installed one (e.g. "
        "`git show HEAD:plugins/goc_solvers/src/goc_solvers/waypoint_sqp.py > old.py`)",
    )
    args = parser.parse_args(argv)
    if args.module is not None:
        _use_module(args.module)
    if os.environ.get("OMP_NUM_THREADS") != "1":
        _emit("warning: OMP_NUM_THREADS is not 1", sys.stderr)
    results: dict[str, Any] = {
        "machine": {"cpu": machine()["cpu"], "python": platform.python_version()},
        "module": str(Path(waypoint_sqp.__file__ or "").resolve()),
        "hessian": args.hessian,
        "scenarios": {},
    }
    for name in args.scenarios.split(","):
        t0 = time.perf_counter()
        calls = load_or_capture(name, args.cycles, None if args.no_cache else args.cache)
        _emit(f"{name}: {len(calls)} solves captured ({time.perf_counter() - t0:.1f} s)")
        picks = {"cold": calls[0], "warm": calls[-1]}
        results["scenarios"][name] = {}
        for label, (where, problem, w0) in picks.items():
            fig = profile_solve(problem, w0, args.repeats, args.hessian)
            fig["where"] = where
            results["scenarios"][name][label] = fig
            _emit(report(name, f"{label} ({where})", fig))
        if args.curvature_probe and hasattr(waypoint_sqp, "_Sym"):
            for label in ("cold", "warm"):
                _, problem, w0 = picks[label]
                probe = curvature_probe(problem, w0, args.repeats)
                results["scenarios"][name][label]["curvature_probe"] = probe
                _emit(f"   curvature probe ({label}): {json.dumps(probe, default=float)}")
        if args.cprofile:
            _, problem, w0 = calls[0]
            _emit(cprofile_top(problem, w0, hessian=args.hessian))
    if args.out is not None:
        args.out.write_text(json.dumps(results, indent=2, default=float))
    return 0


def _use_module(path: Path) -> None:
    """Profile the module at ``path`` (a version of ``waypoint_sqp.py``) from now on."""
    global waypoint_sqp
    spec = importlib.util.spec_from_file_location("waypoint_sqp_profiled", path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    waypoint_sqp = module


def _emit(text: str, stream: TextIO = sys.stdout) -> None:
    """Write one block of the script's output."""
    print(text, file=stream, flush=True)


if __name__ == "__main__":
    raise SystemExit(main())

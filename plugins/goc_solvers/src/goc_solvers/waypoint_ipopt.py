"""Waypoint slot backend: Ipopt (bundled with casadi) on the problem's numeric callbacks.

The problem offers ``f(w)``, ``grad f(w)``, ``g(w)`` and the dense ``J(w)`` only, so each of
``f`` and ``g`` is wrapped in a :class:`casadi.Callback` whose Jacobian is another callback
(``grad f'`` and ``J``); Ipopt builds a limited-memory (L-BFGS) Hessian model. The NLP is::

    min_w f(w)   s.t.   g(w) <= 0,   lower <= w <= upper.

One ``nlpsol`` is built per shape ``(n, m)`` and kept: the callbacks read the problem of the
current call, so later problems of the same shape reuse it (building one costs milliseconds).
Warm start: the primal point is always ``w0``. When the same problem structure (shape,
assignment and constraint labels) was solved before and ``w0`` lies within
``warm_radius`` of that solution, its multipliers are reused as well, with a small initial
barrier parameter (a second ``nlpsol`` with Ipopt's ``warm_start_init_point``).

casadi is optional (``pip install 'goc-solvers[ipopt]'``) and imported on construction.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from goc_framework.errors import PluginError
from goc_framework.interfaces.options import integer_param, real_param
from goc_framework.planning.problems.waypoint import WaypointProblem
from goc_framework.planning.slots import WaypointSolution, WaypointSolver

log = logging.getLogger(__name__)

_MISSING = "waypoint solver 'ipopt' needs casadi: pip install 'goc-solvers[ipopt]'"
_MAX_WARM = 64
"""Structures whose last multipliers are kept for dual warm starts."""
_MAX_HISTORY = 200
"""Cap on Ipopt's L-BFGS memory (``limited_memory_max_history = min(max(6, n), cap)``)."""


def _import_casadi() -> Any:
    """``casadi``, or :class:`PluginError` with the install hint."""
    try:
        import casadi
    except ImportError as exc:
        raise PluginError(_MISSING) from exc
    return casadi


def _start(problem: WaypointProblem, w0: np.ndarray) -> np.ndarray:
    """``w0`` with non-finite entries taken from ``problem.w_guess`` (else 0), in the bounds."""
    w = np.asarray(w0, dtype=float).reshape(problem.n)
    guess = problem.w_guess if len(problem.w_guess) == problem.n else np.zeros(problem.n)
    w = np.where(np.isfinite(w), w, np.where(np.isfinite(guess), guess, 0.0))
    return np.clip(w, problem.lower, problem.upper)


def _quality(problem: WaypointProblem, w: np.ndarray) -> tuple[float, float]:
    """``(f(w), violation(w))``; ``(nan, inf)`` when the problem cannot evaluate ``w``."""
    try:
        return float(problem.objective(w)), float(problem.violation(w))
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        log.debug("cannot evaluate the waypoint problem: %s", exc)
        return float("nan"), float("inf")


class _Holder:
    """The problem the callbacks evaluate, and the last value of each callback.

    Ipopt asks for ``f`` (``g``) again with the gradient (Jacobian) at an accepted trial
    point; the cache of the last point answers that without a second evaluation.
    """

    def __init__(self) -> None:
        self.problem: WaypointProblem | None = None
        self._last: dict[str, tuple[bytes, np.ndarray]] = {}

    def set(self, problem: WaypointProblem | None) -> None:
        """Evaluate ``problem`` from now on (``None``: none); clears the cache."""
        self.problem = problem
        self._last.clear()

    def cached(self, what: str, n: int, rows: int) -> Callable[[np.ndarray], np.ndarray]:
        """``w -> value`` of ``what`` (``f``, ``grad``, ``g``, ``jac``) as a column or matrix."""
        shape = (rows, n) if what in ("grad", "jac") else (rows, 1)

        def call(w: np.ndarray) -> np.ndarray:
            key = w.tobytes()
            hit = self._last.get(what)
            if hit is not None and hit[0] == key:
                return hit[1]
            prob = self.problem
            if prob is None:
                raise RuntimeError("no waypoint problem set")
            try:
                if what == "f":
                    raw: Any = prob.objective(w)
                elif what == "grad":
                    raw = prob.gradient(w)
                elif what == "g":
                    raw = prob.constraints(w)
                else:
                    raw = prob.jacobian(w)
                val = np.asarray(raw, dtype=float).reshape(shape)
            except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
                # Ipopt treats NaN at a trial point as a failed step and backtracks
                log.debug("waypoint %s failed at w=%s: %s", what, w, exc)
                val = np.full(shape, np.nan)
            self._last[what] = (key, val)
            return val

        return call


def _callbacks(ca: Any, holder: _Holder, n: int, m: int) -> tuple[Any, ...]:
    """The callbacks ``f``, ``g`` and their Jacobians, for problems of shape ``(n, m)``."""

    def vec(arg: Any) -> np.ndarray:
        return np.asarray(arg, dtype=float).reshape(n)

    class Jac(ca.Callback):
        """``d out / d w`` from a numeric callback; inputs ``(w, out)`` (``out`` unused)."""

        def __init__(self, name: str, rows: int, fn: Any, opts: dict[str, Any]) -> None:
            ca.Callback.__init__(self)
            self.rows = rows
            self.fn = fn
            self.construct(name, opts)

        def get_n_in(self) -> int:
            return 2

        def get_n_out(self) -> int:
            return 1

        def get_sparsity_in(self, i: int) -> Any:
            return ca.Sparsity.dense(n, 1) if i == 0 else ca.Sparsity(self.rows, 1)

        def get_sparsity_out(self, i: int) -> Any:
            return ca.Sparsity.dense(self.rows, n)

        def eval(self, arg: list[Any]) -> list[Any]:
            return [self.fn(vec(arg[0]))]

    class Fun(ca.Callback):
        """A numeric function of ``w`` with ``rows`` outputs and a Jacobian callback."""

        def __init__(self, name: str, rows: int, fn: Any, jac: Any) -> None:
            ca.Callback.__init__(self)
            self.rows = rows
            self.fn = fn
            self.jac_fn = jac
            self.jac: Jac | None = None
            self.construct(name, {"enable_fd": False})

        def get_n_in(self) -> int:
            return 1

        def get_n_out(self) -> int:
            return 1

        def get_sparsity_in(self, i: int) -> Any:
            return ca.Sparsity.dense(n, 1)

        def get_sparsity_out(self, i: int) -> Any:
            return ca.Sparsity.dense(self.rows, 1)

        def eval(self, arg: list[Any]) -> list[Any]:
            return [self.fn(vec(arg[0]))]

        def has_jacobian(self) -> bool:
            return True

        def get_jacobian(
            self, name: str, inames: list[str], onames: list[str], opts: dict[str, Any]
        ) -> Any:
            self.jac = Jac(name, self.rows, self.jac_fn, opts)
            return self.jac

    f = Fun("wp_f", 1, holder.cached("f", n, 1), holder.cached("grad", n, 1))
    g = Fun("wp_g", m, holder.cached("g", n, m), holder.cached("jac", n, m))
    return f, g


@dataclass
class _Native:
    """The casadi objects of one shape ``(n, m)``: callbacks and the two ``nlpsol``."""

    holder: _Holder
    callbacks: tuple[Any, ...]
    cold: Any
    warm: Any


@dataclass
class _Warm:
    """The last solution of one structure: primal point and multipliers."""

    w: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray


class IpoptWaypointSolver(WaypointSolver):
    """Ipopt through casadi, on the problem's numeric callbacks (L-BFGS Hessian).

    Args:
        tol: Ipopt's overall (scaled KKT) tolerance.
        max_iter: Ipopt's iteration limit.
        feas_tol: Max violation accepted as feasible [m].
        print_level: Ipopt's output level (0: silent).
        warm_radius: Reuse the multipliers of the last solve of the same structure when
            ``|w0 - w_last|_inf`` is at most this [m, rad]; a negative value never does.

    Raises:
        PluginError: casadi is not installed.
        ConfigError: A tolerance is not a finite number > 0, ``max_iter`` not an integer
            >= 1, ``print_level`` not one of Ipopt's levels 0-12, or ``warm_radius`` NaN.
    """

    name = "ipopt"

    def __init__(
        self,
        tol: float = 1e-8,
        max_iter: int = 200,
        feas_tol: float = 1e-4,
        print_level: int = 0,
        warm_radius: float = 0.05,
    ) -> None:
        self.tol = real_param("tol", tol, low=0.0, strict=True)
        self.max_iter = integer_param("max_iter", max_iter)
        self.feas_tol = real_param("feas_tol", feas_tol, low=0.0, strict=True)
        self.print_level = integer_param("print_level", print_level, low=0, high=12)
        self.warm_radius = real_param("warm_radius", warm_radius, finite=False)
        self._ca = _import_casadi()
        self._native: dict[tuple[int, int], _Native] = {}
        self._warm: OrderedDict[tuple[Any, ...], _Warm] = OrderedDict()

    def _options(self, n: int, warm: bool) -> dict[str, Any]:
        """Ipopt options; the L-BFGS memory covers ``n`` pairs (fewer stall on these NLPs)."""
        opts: dict[str, Any] = {
            "print_time": self.print_level > 0,
            "error_on_fail": False,
            "ipopt.print_level": self.print_level,
            "ipopt.sb": "yes",
            "ipopt.tol": self.tol,
            "ipopt.max_iter": self.max_iter,
            "ipopt.hessian_approximation": "limited-memory",
            "ipopt.limited_memory_max_history": int(min(max(6, n), _MAX_HISTORY)),
        }
        if warm:
            opts.update(
                {
                    "ipopt.warm_start_init_point": "yes",
                    "ipopt.mu_init": 1e-6,
                    "ipopt.warm_start_bound_push": 1e-8,
                    "ipopt.warm_start_bound_frac": 1e-8,
                    "ipopt.warm_start_slack_bound_push": 1e-8,
                    "ipopt.warm_start_slack_bound_frac": 1e-8,
                    "ipopt.warm_start_mult_bound_push": 1e-8,
                }
            )
        return opts

    def _native_for(self, n: int, m: int) -> _Native:
        """The callbacks and solvers for shape ``(n, m)``, built on first use."""
        key = (n, m)
        if key not in self._native:
            ca = self._ca
            holder = _Holder()
            f, g = _callbacks(ca, holder, n, m)
            w = ca.MX.sym("w", n)
            nlp = {"x": w, "f": f(w), "g": g(w)}
            cold = ca.nlpsol("wp_ipopt", "ipopt", nlp, self._options(n, False))
            warm = ca.nlpsol("wp_ipopt_warm", "ipopt", nlp, self._options(n, True))
            self._native[key] = _Native(holder, (f, g), cold, warm)
        return self._native[key]

    @staticmethod
    def _structure(problem: WaypointProblem, m: int) -> tuple[Any, ...]:
        """What must match for multipliers to carry over: shape, assignment, row labels."""
        return (problem.n, m, problem.assign, tuple(t.label for t in problem.terms))

    def solve(self, problem: WaypointProblem, w0: np.ndarray) -> WaypointSolution:
        """Minimise ``f(w)`` s.t. ``g(w) <= 0`` and the bounds, from ``w0``."""
        n = problem.n
        if n == 0:
            return WaypointSolution(True, np.zeros(0), 0.0, problem.violation(np.zeros(0)))
        w0 = _start(problem, w0)
        try:
            m = len(problem.constraints(w0))
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            log.debug("cannot evaluate the waypoint problem: %s", exc)
            return WaypointSolution(False, w0, float("nan"), float("inf"), info={"error": str(exc)})
        native = self._native_for(n, m)
        key = self._structure(problem, m)
        prev = self._warm.get(key)
        use_warm = prev is not None and float(np.max(np.abs(w0 - prev.w))) <= self.warm_radius
        args: dict[str, Any] = {
            "x0": w0,
            "lbx": problem.lower,
            "ubx": problem.upper,
            "lbg": np.full(m, -np.inf),
            "ubg": np.zeros(m),
        }
        if use_warm and prev is not None:
            args.update(lam_x0=prev.lam_x, lam_g0=prev.lam_g)
        nlp = native.warm if use_warm else native.cold
        native.holder.set(problem)
        try:
            res = nlp(**args)
            stats = nlp.stats()
        except (RuntimeError, ValueError, ArithmeticError) as exc:
            log.debug("Ipopt failed: %s", exc)
            obj, viol = _quality(problem, w0)
            return WaypointSolution(False, w0, obj, viol, info={"error": str(exc)})
        finally:
            native.holder.set(None)
        w = np.asarray(res["x"], dtype=float).reshape(n)
        if not np.all(np.isfinite(w)):
            w = w0
        obj, viol = _quality(problem, w)
        status = str(stats.get("return_status", ""))
        if stats.get("success", False):
            self._warm[key] = _Warm(
                w.copy(),
                np.asarray(res["lam_x"], dtype=float).reshape(n),
                np.asarray(res["lam_g"], dtype=float).reshape(m),
            )
            self._warm.move_to_end(key)
            while len(self._warm) > _MAX_WARM:
                self._warm.popitem(last=False)
        return WaypointSolution(
            success=bool(np.isfinite(obj) and viol <= self.feas_tol),
            w=w,
            objective=obj,
            violation=viol,
            iterations=int(stats.get("iter_count", 0)),
            info={"status": status, "warm_start": use_warm},
        )

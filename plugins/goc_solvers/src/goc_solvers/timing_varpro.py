"""Variable-projection timing backend: an active-set Newton method on the taus only.

The waypoint velocities are eliminated exactly for every tau vector
(:meth:`~goc_framework.planning.problems.timing.TimingModel.velocities`), leaving the smooth reduced
objective ``f(x) = min_V J(x, V)`` of the stacked taus ``x`` with its exact gradient and
Hessian. ``f`` is minimised over the polyhedron

``A_eq x = 0``, ``A_le x <= -gap``, ``tau_min <= x <= tau_max``

by a primal active-set method: every iterate is feasible; on the current working set (the
equalities plus the inequalities held active) a Newton step in the null space of the
working rows is taken, with the reduced Hessian's eigenvalues made positive
(``|lambda|``, floored) so the step descends even where ``f`` is not convex; a ratio test
stops at the first blocking inequality, which then joins the working set; an Armijo
backtracking search on ``f`` guards the step. When the reduced gradient vanishes, the
inequality with the most negative Lagrange multiplier leaves the working set; when none
is negative the point is a KKT point.

A feasible start is the warm start ``problem.tau_init`` (or, cold, the per-segment
heuristic :func:`~goc_solvers._timing_common.cold_guesses`) pushed onto the constraints by
a longest-path (Bellman-Ford) pass over the arrival times, which also proves infeasibility
(a positive cycle of the difference constraints). ``f`` need not be convex: a large initial
velocity can give an agent's first segment two basins, and a cold solve then runs from both
and keeps the better optimum.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from goc_framework.interfaces.options import integer_param, real_param
from goc_framework.planning.problems.timing import (
    TimingModel,
    TimingProblem,
    constraint_matrices,
    unstack_taus,
)
from goc_framework.planning.slots import TimingSolution, TimingSolver
from goc_solvers._timing_common import (
    cold_guesses,
    empty_solution,
    fallback_solution,
    joint_value,
    warm_guess,
)

__all__ = ["VarProTimingSolver"]

logger = logging.getLogger(__name__)

_EPS = float(np.finfo(float).eps)


@dataclass
class _Structure:
    """Everything about a problem that depends only on its ``structure_key``.

    Attributes:
        n: Number of stacked taus.
        n_le: Number of le rows.
        G: Inequality rows ``(n_le + 2n, n)``: le rows, then ``-I`` (lower), then ``I``.
        eq_basis: Orthonormal basis ``(r, n)`` of the row space of ``A_eq``.
        chain_prev: Per stacked tau, the arrival-time node before it (0 = the origin).
        cross_u: Tail nodes of the le/eq difference-constraint edges.
        cross_v: Head nodes of the le/eq edges.
        cross_is_le: Whether each cross edge comes from an le row (weight ``gap``).
        last_active: Working set of the last solve with this structure.
    """

    n: int
    n_le: int
    G: np.ndarray
    eq_basis: np.ndarray
    chain_prev: np.ndarray
    cross_u: np.ndarray
    cross_v: np.ndarray
    cross_is_le: np.ndarray
    last_active: list[int] = field(default_factory=list)


def _build_structure(problem: TimingProblem) -> _Structure:
    """Constraint rows, equality basis and difference-constraint graph of ``problem``."""
    n = problem.num_taus
    a_le, _, a_eq, _ = constraint_matrices(problem)
    eye = np.eye(n)
    g_mat = np.vstack([a_le, -eye, eye])
    if a_eq.shape[0]:
        _, sing, vt = np.linalg.svd(a_eq, full_matrices=False)
        rank = int(np.sum(sing > 1e-10 * max(1.0, float(sing[0]))))
        eq_basis = vt[:rank].copy()
    else:
        eq_basis = np.zeros((0, n))
    off = problem.offsets
    chain_prev = np.zeros(n, dtype=int)
    for j, n_j in enumerate(problem.sizes):
        nodes = 1 + off[j] + np.arange(n_j)
        chain_prev[off[j] : off[j + 1]] = np.concatenate(([0], nodes[:-1]))[:n_j]

    def node(rows: np.ndarray, col_j: int, col_l: int) -> np.ndarray:
        return 1 + off[rows[:, col_j]] + rows[:, col_l]

    le, eq = problem.le, problem.eq
    cross_u = np.concatenate([node(le, 0, 1), node(eq, 0, 1), node(eq, 2, 3)]).astype(int)
    cross_v = np.concatenate([node(le, 2, 3), node(eq, 2, 3), node(eq, 0, 1)]).astype(int)
    cross_is_le = np.zeros(cross_u.size, dtype=bool)
    cross_is_le[: le.shape[0]] = True
    return _Structure(
        n=n,
        n_le=int(a_le.shape[0]),
        G=g_mat,
        eq_basis=eq_basis,
        chain_prev=chain_prev,
        cross_u=cross_u,
        cross_v=cross_v,
        cross_is_le=cross_is_le,
    )


def _longest_path(
    n_nodes: int, tail: np.ndarray, head: np.ndarray, weight: np.ndarray
) -> np.ndarray | None:
    """Least potentials ``t >= 0`` with ``t[head] >= t[tail] + weight`` and ``t[0] = 0``.

    Vectorised Bellman-Ford: converges in at most ``n_nodes`` sweeps unless a positive
    cycle (or a cycle through the pinned origin) makes the constraints infeasible.

    Returns:
        The potentials ``(n_nodes,)`` [s], or ``None`` when infeasible.
    """
    t = np.full(n_nodes, -np.inf)
    t[0] = 0.0
    for _ in range(n_nodes + 2):
        new = t.copy()
        np.maximum.at(new, head, t[tail] + weight)
        if new[0] > 1e-9:
            return None
        new[0] = 0.0
        finite = np.isfinite(t)
        if np.all(finite) and np.all(new - t <= 1e-12 * (1.0 + np.abs(t))):
            return new
        t = new
    return None


class VarProTimingSolver(TimingSolver):
    """Timing backend: exact variable projection + active-set Newton on the taus.

    Attributes:
        tol: KKT tolerance on the reduced gradient and the multipliers [1].
        max_iter: Maximum outer iterations (Newton steps and working-set changes).
        feas_tol: Tolerance of constraint feasibility for a warm start [s].
        max_line_search: Maximum backtracking halvings per step.
    """

    name = "varpro"
    objective = "paper"

    def __init__(
        self,
        tol: float = 1e-8,
        max_iter: int = 100,
        feas_tol: float = 1e-9,
        max_line_search: int = 40,
    ) -> None:
        """Configure the solver.

        Args:
            tol: KKT tolerance on the reduced gradient and the multipliers [1].
            max_iter: Maximum outer iterations.
            feas_tol: Feasibility tolerance for accepting a warm start as it is [s].
            max_line_search: Maximum backtracking halvings per step.

        Raises:
            ConfigError: A tolerance is not a finite number > 0, or a count not an
                integer >= 1.
        """
        self.tol = real_param("tol", tol, low=0.0, strict=True)
        self.max_iter = integer_param("max_iter", max_iter)
        self.feas_tol = real_param("feas_tol", feas_tol, low=0.0, strict=True)
        self.max_line_search = integer_param("max_line_search", max_line_search)
        self._structures: dict[tuple[object, ...], _Structure] = {}

    # -- public ---------------------------------------------------------------------------

    def solve(self, problem: TimingProblem) -> TimingSolution:
        """Solve the timing problem; never raises on numerical trouble.

        Args:
            problem: The timing problem; ``problem.tau_init`` is used as a warm start when
                it has the right shapes.

        Returns:
            The solution; ``success=False`` with the best point found on failure.
        """
        started = time.perf_counter()
        best: dict[str, Any] = {}
        try:
            solution = self._solve(problem, best)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            logger.warning("varpro timing solve failed: %s", exc)
            solution = self._fallback(problem, best, f"numerical failure: {exc}")
        solution.info["time_s"] = time.perf_counter() - started
        return solution

    # -- internals ------------------------------------------------------------------------

    def _structure(self, problem: TimingProblem) -> _Structure:
        """The cached structure of ``problem`` (built on first use)."""
        key = problem.structure_key
        struct = self._structures.get(key)
        if struct is None:
            if len(self._structures) > 64:
                self._structures.clear()
            struct = _build_structure(problem)
            self._structures[key] = struct
        return struct

    @staticmethod
    def _rhs(problem: TimingProblem, struct: _Structure) -> np.ndarray:
        """Right-hand side ``h`` of ``G x <= h``."""
        n = struct.n
        return np.concatenate(
            [
                np.full(struct.n_le, -problem.gap),
                np.full(n, -problem.tau_min),
                np.full(n, problem.tau_max),
            ]
        )

    def _feasible_start(
        self,
        problem: TimingProblem,
        struct: _Structure,
        h: np.ndarray,
        guess: np.ndarray,
    ) -> np.ndarray | None:
        """A feasible point near ``guess`` or ``None`` when the constraints are infeasible."""
        lo, hi = problem.tau_min, problem.tau_max
        x = np.clip(guess, lo, hi)
        if self._violation(struct, h, x) <= self.feas_tol:
            return x
        n = struct.n
        nodes = np.arange(1, n + 1)
        cross_w = np.where(struct.cross_is_le, problem.gap, 0.0)
        tail = np.concatenate([struct.chain_prev, nodes, struct.cross_u])
        head = np.concatenate([nodes, struct.chain_prev, struct.cross_v])
        for chain_w in (x, np.full(n, lo)):
            weight = np.concatenate([chain_w, np.full(n, -hi), cross_w])
            times = _longest_path(n + 1, tail, head, weight)
            if times is None:
                continue
            cand = np.clip(times[nodes] - times[struct.chain_prev], lo, hi)
            if self._violation(struct, h, cand) <= 1e-9 * max(1.0, hi):
                return cand
        return None

    @staticmethod
    def _violation(struct: _Structure, h: np.ndarray, x: np.ndarray) -> float:
        """Max violation of ``G x <= h`` and ``A_eq x = 0``."""
        viol = float(np.max(struct.G @ x - h, initial=0.0))
        if struct.eq_basis.shape[0]:
            viol = max(viol, float(np.max(np.abs(struct.eq_basis @ x))))
        return viol

    def _fallback(
        self, problem: TimingProblem, best: dict[str, Any], reason: str
    ) -> TimingSolution:
        """A ``success=False`` solution at the best point recorded so far."""
        return fallback_solution(problem, best, reason)

    def _solve(self, problem: TimingProblem, best: dict[str, Any]) -> TimingSolution:
        """The solve proper (may raise on numerical trouble; :meth:`solve` catches)."""
        model = problem.model
        n = model.n
        if n == 0:
            return empty_solution(problem, {"warm": False, "active": 0})
        if not (np.all(np.isfinite(model.dx)) and np.all(np.isfinite(model.fixed_values))):
            logger.warning("timing problem has non-finite points or velocities")
            return self._fallback(problem, best, "non-finite input")
        struct = self._structure(problem)
        h = self._rhs(problem, struct)
        warm_x = warm_guess(problem)
        warm = warm_x is not None
        guesses = [warm_x] if warm_x is not None else cold_guesses(problem, model)
        best["x"] = np.clip(guesses[0], problem.tau_min, problem.tau_max)
        found: tuple[float, np.ndarray, dict[str, Any]] | None = None
        iterations = 0
        for guess in guesses:
            x = self._feasible_start(problem, struct, h, guess)
            if x is None:
                best["info"] = {"warm": warm, "violation": self._violation(struct, h, best["x"])}
                logger.info("timing problem is infeasible")
                return self._fallback(problem, best, "infeasible constraints")
            if found is None:
                best["x"] = x
            x, its, converged, info = self._active_set(problem, model, struct, h, x, best)
            iterations += its
            info.update(warm=warm, starts=len(guesses), violation=self._violation(struct, h, x))
            if not converged:
                if found is None:
                    best.update(x=x, iterations=iterations, info=info)
                continue
            objective = model.objective(x)
            if np.isfinite(objective) and (found is None or objective < found[0]):
                found = (objective, x, info)
        if found is None:
            best["iterations"] = iterations
            return self._fallback(problem, best, best.get("info", {}).get("reason", "failed"))
        objective, x, info = found
        vel = model.velocities(x)
        return TimingSolution(
            success=True,
            taus=unstack_taus(problem, x),
            velocities=model.split_velocities(vel),
            objective=joint_value(model, x, vel),
            iterations=iterations,
            info=info,
        )

    def _active_set(
        self,
        problem: TimingProblem,
        model: TimingModel,
        struct: _Structure,
        h: np.ndarray,
        x: np.ndarray,
        best: dict[str, Any],
    ) -> tuple[np.ndarray, int, bool, dict[str, Any]]:
        """Primal active-set Newton iterations from the feasible point ``x``.

        Returns:
            ``(x, iterations, converged, info)``.
        """
        n = struct.n
        g_mat = struct.G
        n_le = struct.n_le
        lo, hi = problem.tau_min, problem.tau_max
        eq_basis = struct.eq_basis
        n_eq = eq_basis.shape[0]

        def snap(x: np.ndarray, idx: int) -> None:
            """Put ``x`` exactly on the bound constraint ``idx`` (no-op for le rows)."""
            if idx >= n_le + n:
                x[idx - n_le - n] = hi
            elif idx >= n_le:
                x[idx - n_le] = lo

        def basis(work: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
            """Null-space basis ``Z`` of the working rows and their SVD factors."""
            rows = np.vstack([eq_basis, g_mat[work]]) if work else eq_basis
            if rows.shape[0] == 0:
                return np.eye(n), np.zeros((0, 0)), np.zeros(0), np.zeros((0, n))
            u, s, vt = np.linalg.svd(rows, full_matrices=True)
            r = rows.shape[0]
            return vt[r:].T, u, s, vt[:r]

        # Initial working set: active inequalities, greedily kept linearly independent.
        slack = h - g_mat @ x
        work: list[int] = []
        z_mat = basis(work)[0]
        candidates = [i for i in struct.last_active if i < slack.size and slack[i] <= 1e-9]
        candidates += [int(i) for i in np.flatnonzero(slack <= 1e-9) if int(i) not in candidates]
        for i in candidates:
            if z_mat.shape[1] == 0:
                break
            row = g_mat[i]
            if np.linalg.norm(z_mat.T @ row) > 1e-8 * np.linalg.norm(row):
                work.append(i)
                snap(x, i)
                z_mat = basis(work)[0]
        z_mat, u_mat, sing, vt_r = basis(work)
        in_work = np.zeros(g_mat.shape[0], dtype=bool)
        in_work[work] = True

        f, g, hess = model.objective_gradient_hessian(x)
        fresh_hessian = True
        reason = "max_iter reached"
        converged = False
        iterations = 0
        kkt = float("inf")
        n_evals = 1
        while iterations < self.max_iter:
            iterations += 1
            red_g = z_mat.T @ g
            kkt = float(np.max(np.abs(red_g), initial=0.0))
            if kkt <= self.tol:
                if not work:
                    converged = True
                    reason = "converged"
                    break
                lam = -(u_mat / sing) @ (vt_r @ g)
                mult = lam[n_eq:]
                k = int(np.argmin(mult))
                if mult[k] >= -self.tol:
                    converged = True
                    reason = "converged"
                    break
                in_work[work[k]] = False
                del work[k]
                z_mat, u_mat, sing, vt_r = basis(work)
                continue
            if not fresh_hessian:
                f, g, hess = model.objective_gradient_hessian(x)
                fresh_hessian = True
                n_evals += 1
            red_h = z_mat.T @ hess @ z_mat
            evals, evecs = np.linalg.eigh(0.5 * (red_h + red_h.T))
            floor = 1e-10 * max(1.0, float(np.max(np.abs(evals))))
            step_r = evecs @ ((evecs.T @ red_g) / np.maximum(np.abs(evals), floor))
            p = -(z_mat @ step_r)
            slope = float(g @ p)
            if not slope < 0.0:
                reason = "no descent direction"
                break
            # Ratio test against the inactive inequalities.
            gp = g_mat @ p
            slack = np.maximum(h - g_mat @ x, 0.0)
            blocking = (~in_work) & (gp > 1e-14 * np.linalg.norm(p))
            alpha_block, block = np.inf, -1
            if np.any(blocking):
                ratios = np.where(blocking, slack / np.where(blocking, gp, 1.0), np.inf)
                block = int(np.argmin(ratios))
                alpha_block = float(ratios[block])
            # Relative step cap (keeps the Newton model local): x/5 <= x + a p <= 5 x.
            with np.errstate(divide="ignore"):
                cap_lo = np.where(p < 0.0, 0.8 * x / -p, np.inf)
                cap_hi = np.where(p > 0.0, 4.0 * x / p, np.inf)
            alpha_cap = float(min(np.min(cap_lo), np.min(cap_hi)))
            alpha0 = min(1.0, alpha_block, alpha_cap)
            hit = alpha_block <= min(1.0, alpha_cap)
            if alpha0 <= 0.0:
                if not hit:
                    reason = "zero step"
                    break
                work.append(block)
                in_work[block] = True
                snap(x, block)
                z_mat, u_mat, sing, vt_r = basis(work)
                continue
            alpha = alpha0
            accepted = False
            f_tol = 10.0 * _EPS * abs(f)
            for _ in range(self.max_line_search):
                x_new = x + alpha * p
                f_new = model.objective(x_new)
                n_evals += 1
                if f_new <= f + 1e-4 * alpha * slope + f_tol:
                    accepted = True
                    break
                alpha *= 0.5
            if not accepted:
                reason = "line search failed"
                break
            x = np.clip(x_new, lo, hi)
            if hit and alpha == alpha0:
                work.append(block)
                in_work[block] = True
                snap(x, block)
                z_mat, u_mat, sing, vt_r = basis(work)
            best["x"] = x
            # The Hessian is only formed when another Newton step is needed.
            f, g = model.objective_gradient(x)
            fresh_hessian = False
            n_evals += 1
        struct.last_active = list(work)
        info = {
            "reason": reason,
            "kkt": kkt,
            "active": len(work),
            "evaluations": n_evals,
        }
        return x, iterations, converged, info

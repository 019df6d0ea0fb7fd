"""The framework's own checks of the suites' references and measures (no backend involved).

The timing and horizon ``solution_quality`` measure every constraint in its own units; the
timing limits are validated; the horizon suite's random instance makes every kind of row
active; ``pairs_in_range`` keeps exactly the pairs that can meet, and bad pairs are refused.
"""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from goc_framework.planning.problems.horizon import (
    HorizonProblem,
    HorizonProblemError,
    pairs_in_range,
    solution_quality,
)
from goc_framework.planning.problems.timing import (
    TimingProblemError,
    optimal_velocities,
    total_objective,
)
from goc_framework.planning.problems.timing import solution_quality as timing_quality
from goc_framework.planning.slots import HorizonSolution, TimingSolution
from goc_framework.testing.horizon_problems import (
    APART,
    DT,
    D,
    dense_reference,
    hard_violation,
    kinematics,
    make_problem,
    modelled_cost,
    separations,
    team_apart,
)
from goc_framework.testing.timing_problems import problem_of


def test_solution_quality_measures_every_constraint() -> None:
    problem = problem_of(
        [[[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]], [[0.0, 1.0], [1.0, 1.0]]],
        v0=[[0.1, 0.0], [0.0, 0.2]],
        stops=[[True, False], [False]],
        le=[[0, 0, 1, 0]],
        eq=[[0, 1, 1, 0]],
        gap=0.5,
        tau_max=5.0,
    )
    taus = [np.array([1.0, 1.0]), np.array([2.0])]
    vel, _ = optimal_velocities(problem, taus)
    good = TimingSolution(True, taus, vel, 0.0)
    value, violation = timing_quality(problem, good)
    assert violation <= 1e-15
    assert value == pytest.approx(total_objective(problem, taus, vel))

    def violation_of(taus: list[np.ndarray], vel: list[np.ndarray]) -> float:
        return timing_quality(problem, TimingSolution(True, taus, vel, 0.0))[1]

    assert violation_of([np.array([1.0, 1.5]), np.array([2.0])], vel) == pytest.approx(0.5)
    assert violation_of([np.array([1.8, 0.2]), np.array([2.0])], vel) == pytest.approx(0.3)
    assert violation_of([np.array([3.0, 3.0]), np.array([6.0])], vel) == pytest.approx(1.0)
    for j, row, delta in ((0, 0, 0.25), (0, 1, 0.5), (0, 2, 0.125), (1, 1, 0.75)):
        bent = [v.copy() for v in vel]
        bent[j][row, 1] += delta
        assert violation_of(taus, bent) == pytest.approx(delta)
    with pytest.raises(TimingProblemError):
        violation_of(taus, [vel[0]])
    assert violation_of(taus, [v * np.nan for v in vel]) == float("inf")


def test_limits_are_validated_and_not_structural() -> None:
    base = problem_of([[[0.0, 0.0], [1.0, 0.0]]])
    other = replace(base, v_max=np.array([1.0, 2.0]), a_max=None)
    assert other.structure_key == base.structure_key
    np.testing.assert_array_equal(other.v_max, [1.0, 2.0])
    assert other.a_max is None
    with pytest.raises(ValueError, match="read-only"):
        other.v_max[0] = 3.0  # type: ignore[index]
    for bad in ([1.0], [1.0, 0.0], [1.0, np.inf]):
        with pytest.raises(TimingProblemError):
            replace(base, v_max=np.array(bad))
        with pytest.raises(TimingProblemError):
            replace(base, a_max=np.array(bad))


def test_random_instance_has_active_constraints() -> None:
    problem, x, _ = dense_reference(0)
    v, a = kinematics(problem, x)
    assert np.any(np.abs(v) >= problem.v_max - 1e-7)
    assert np.any(np.abs(a) >= problem.a_max - 1e-7)
    assert np.any(x[..., 2] <= problem.lower[2] + 1e-7)
    assert np.any(separations(problem, x) <= problem.min_distance + 1e-7)
    assert hard_violation(problem, x) <= 1e-9


def _with_positions(problem: HorizonProblem, positions: np.ndarray) -> HorizonSolution:
    return HorizonSolution(True, positions, kinematics(problem, positions)[0])


def test_solution_quality_of_the_reference_is_zero() -> None:
    q0 = APART[:2]
    ref = q0[None] + DT * np.arange(1, 5)[:, None, None] * np.array([0.1, 0.0, 0.0, 0.2])
    problem = make_problem(
        q0, ref, qd0=np.broadcast_to([0.1, 0.0, 0.0, 0.2], (2, D)), ref_vel=np.zeros((4, 2, D))
    )
    objective, violation = solution_quality(problem, _with_positions(problem, ref))
    assert violation == 0.0
    assert objective == pytest.approx(modelled_cost(problem, ref, np.zeros(4)), abs=1e-12)


def test_solution_quality_measures_violations_in_row_units() -> None:
    q0 = np.zeros((1, D))
    x = np.zeros((2, 1, D))
    problem = make_problem(q0, x, upper=np.array([0.5, 1.0, 1.0, 1.0]), v_max=np.full(D, 1.0))
    x[:, 0, 0] = 0.6  # 0.1 m above the bound, but v_1 = 12 m/s against v_max = 1 m/s
    _, violation = solution_quality(problem, _with_positions(problem, x))
    assert violation == pytest.approx(11.0)
    x[:, 0, 0] = [0.04, 0.08]  # v = 0.8 m/s, a = (16, 0) m/s^2: only acceleration violated
    slow = make_problem(q0, x, v_max=np.full(D, 1.0), a_max=np.full(D, 10.0))
    assert solution_quality(slow, _with_positions(slow, x))[1] == pytest.approx(6.0)
    wide = make_problem(q0, x, upper=np.array([0.05, 1.0, 1.0, 1.0]))
    assert solution_quality(wide, _with_positions(wide, x))[1] == pytest.approx(0.03)
    assert hard_violation(wide, x) == pytest.approx(0.03)


def test_solution_quality_prices_separation_with_the_implied_slack() -> None:
    q0 = np.array([[0.0, 0.0, 0.3, 0.0], [0.1, 0.0, 0.3, 0.0]])
    x = np.broadcast_to(q0, (3, 2, D)).copy()
    x[1, 1, 0] = 0.5  # far enough at k = 2 only
    problem = make_problem(q0, x, min_distance=0.25, w_acc=0.0, w_vel=0.0)
    objective, violation = solution_quality(problem, _with_positions(problem, x))
    slack = np.maximum(0.25 - np.abs(x[:, 1, 0] - x[:, 0, 0]), 0.0)
    np.testing.assert_allclose(slack, [0.15, 0.0, 0.15])
    assert violation == 0.0
    assert objective == pytest.approx(modelled_cost(problem, x, slack), rel=1e-12)


def test_solution_quality_rejects_bad_positions() -> None:
    problem = make_problem(np.zeros((1, D)), np.zeros((3, 1, D)))
    bad = np.zeros((3, 1, D))
    bad[1, 0, 2] = np.nan
    assert solution_quality(problem, HorizonSolution(False, bad, bad)) == (np.inf, np.inf)
    with pytest.raises(HorizonProblemError, match="shape"):
        solution_quality(problem, HorizonSolution(True, np.zeros((2, 1, D)), np.zeros(1)))


def test_pairs_in_range_keeps_exactly_the_pairs_that_can_meet() -> None:
    q0, ref, v_max = team_apart()
    h = ref.shape[0]
    kept = pairs_in_range(q0, v_max, DT, h, 0.1)
    assert kept.tolist() == [[0, 1]]
    # the oracle: two agents at full speed towards each other for H steps stay apart
    reach = h * DT * np.linalg.norm(v_max[:3])
    for i, j in itertools.combinations(range(4), 2):
        gap = np.linalg.norm(q0[i, :3] - q0[j, :3])
        assert ([i, j] in kept.tolist()) == (gap - 2 * reach <= 0.1 + 1e-3)
    everyone = pairs_in_range(q0, np.full(D, 50.0), DT, h, 0.1)
    assert everyone.tolist() == [list(p) for p in itertools.combinations(range(4), 2)]


@pytest.mark.parametrize(
    "pairs", [[[1, 0]], [[0, 4]], [[-1, 2]], [[0, 2], [0, 1]], [[0, 1], [0, 1]]]
)
def test_bad_pairs_are_refused(pairs: list[list[int]]) -> None:
    q0, ref, _ = team_apart()
    with pytest.raises(HorizonProblemError, match="pairs"):
        make_problem(q0, ref, pairs=np.array(pairs))

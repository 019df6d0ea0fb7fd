"""Tracking faults: an arm that does not follow its command is seen and reported."""

from __future__ import annotations

import numpy as np
import pytest

from goc_framework import load_task, registry
from goc_framework.errors import ConfigError
from goc_framework.experiments.episode import run_episode
from goc_framework.experiments.tracking import TrackingMonitor, expected_positions
from goc_framework.interfaces.world import Command, Observation, TrackingLimits
from goc_framework.mpc.planner import GocMpcPlanner
from goc_framework.perception.sources import GroundTruth

DT = 0.05
SPEED = 0.2  # [m/s] along x, every agent


def obs_at(t: float, xs: list[float]) -> Observation:
    """Agents at ``x = xs[j]`` (y = 0.1 j, z = 0.1) at time ``t``."""
    m = len(xs)
    q = np.zeros((m, 4))
    q[:, 0], q[:, 1], q[:, 2] = xs, 0.1 * np.arange(m), 0.1
    return Observation(
        t=t, q=q, qd=np.zeros((m, 4)), gripper_closed=np.zeros(m, bool), keypoints={}
    )


def command_from(obs: Observation, horizon: int = 10) -> Command:
    """Samples ``k dt`` ahead moving every agent at :data:`SPEED` along ``x``."""
    k = np.arange(1, horizon + 1)[:, None, None]
    step = np.zeros((1, obs.q.shape[0], 4))
    step[..., 0] = SPEED * DT
    pos = obs.q[None] + k * step
    return Command(DT, pos, np.zeros_like(pos), np.zeros(obs.q.shape[0], bool))


def run_monitor(
    moves: list[list[float]], limits: TrackingLimits
) -> tuple[TrackingMonitor, list[float]]:
    """Feed a monitor ``len(moves)`` steps; ``moves[i][j]`` is agent ``j``'s achieved share
    of its commanded step ``i`` (1 follows, 0 stands still)."""
    m = len(moves[0])
    mon = TrackingMonitor(limits, m)
    obs = obs_at(0.0, [0.0] * m)
    declared_at = []
    for i, share in enumerate(moves):
        cmd = command_from(obs)
        xs = [obs.q[j, 0] + share[j] * SPEED * DT for j in range(m)]
        nxt = obs_at((i + 1) * DT, xs)
        declared_at += [f.t for f in mon.update(obs, cmd, nxt)]
        obs = nxt
    return mon, declared_at


def test_expected_positions_interpolate_the_command_from_where_it_was_sent() -> None:
    before = obs_at(1.0, [0.0, 0.5])
    cmd = command_from(before)
    # 1.5 samples ahead: x moved 1.5 steps; the last sample holds after the horizon
    want = before.q[:, :3].copy()
    want[:, 0] += 1.5 * SPEED * DT
    np.testing.assert_allclose(expected_positions(before, cmd, 1.0 + 1.5 * DT), want)
    far = expected_positions(before, cmd, 1.0 + 100 * DT)
    np.testing.assert_allclose(far[:, 0], before.q[:, 0] + 10 * SPEED * DT)
    np.testing.assert_allclose(expected_positions(before, cmd, 1.0), before.q[:, :3])


def test_a_stalled_arm_is_a_fault_and_the_one_that_follows_is_not() -> None:
    limits = TrackingLimits()
    mon, declared = run_monitor([[1.0, 0.0]] * 80, limits)
    assert [f.agent for f in mon.faults] == [1]
    fault = mon.faults[0]
    assert fault.progress == pytest.approx(0.0, abs=1e-12)  # made good none of its travel
    # the stalled arm is SPEED * lookahead behind the command sent a lookahead before
    assert fault.error == pytest.approx(SPEED * limits.lookahead, rel=1e-6)
    assert mon.max_error[0] == pytest.approx(0.0, abs=1e-12)
    # declared as soon as a whole window has been seen (the first check is at DT)
    assert fault.t == pytest.approx(DT + limits.max_time)
    assert fault.since == pytest.approx(limits.lookahead)  # the first check off its path
    assert declared == [fault.t]


def test_a_slow_stall_is_a_fault_though_it_never_strays_far() -> None:
    """Commanded 3 mm per step (a plan restarted from rest each cycle), making none of it."""
    limits = TrackingLimits()
    slow = [[0.0]] * 60
    mon = TrackingMonitor(limits, 1)
    obs = obs_at(0.0, [0.0])
    for i in range(len(slow)):
        cmd = command_from(obs)
        cmd.positions[:, :, 0] = obs.q[0, 0] + 0.003 * np.arange(1, 11)[:, None]
        nxt = obs_at((i + 1) * DT, [obs.q[0, 0]])
        mon.update(obs, cmd, nxt)
        obs = nxt
    assert len(mon.faults) == 1 and mon.max_error[0] < limits.max_error
    assert mon.faults[0].progress == pytest.approx(0.0, abs=1e-12)


def test_errors_in_less_than_the_fraction_of_the_window_are_no_fault() -> None:
    limits = TrackingLimits()
    # stands still one step in three: 2/3 of the travel made good, 2.7 cm behind at most
    pattern = [[0.0] if i % 3 == 0 else [1.0] for i in range(100)]
    mon, _ = run_monitor(pattern, limits)
    assert mon.faults == []
    # a stall in bursts: 0.25 s stalled, then 1 s following, repeated
    burst = ([[0.0]] * 5 + [[1.0]] * 20) * 5
    mon, _ = run_monitor(burst, limits)
    assert mon.faults == [] and mon.max_error[0] > limits.max_error


def test_a_fault_ends_when_the_arm_follows_again_and_a_new_stall_is_a_new_fault() -> None:
    limits = TrackingLimits()
    stall, follow = [[0.0]] * 40, [[1.0]] * 40
    mon, declared = run_monitor(stall + follow + stall, limits)
    assert len(mon.faults) == 2 and len(declared) == 2
    assert mon.faults[1].since > 80 * DT - 1e-9  # the second began with the second stall


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("max_error", 0.0),
        ("max_time", -1.0),
        ("lookahead", float("nan")),
        ("fraction", 1.5),
        ("min_travel", -0.1),
        ("min_progress", 0.0),
    ],
)
def test_tracking_limits_reject_bad_values(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=field):
        TrackingLimits(**{field: value})


class StuckArm:
    """A kinematic world whose agent ``stuck`` ignores its commands after ``after`` [s]."""

    def __init__(self, stuck: int, after: float) -> None:
        self.world = registry.create("env", "kinematic")
        self.stuck, self.after = stuck, after
        self.last: Observation | None = None

    def reset(self, task, seed):
        self.last = self.world.reset(task, seed)
        return self.last

    def step(self, command: Command):
        assert self.last is not None
        if self.last.t >= self.after:
            pos = np.array(command.positions, float)
            pos[:, self.stuck] = self.last.q[self.stuck]
            command = Command(command.dt, pos, np.zeros_like(pos), command.gripper_close)
        self.last = self.world.step(command)
        return self.last

    def __getattr__(self, name: str):
        return getattr(self.world, name)


def planner() -> GocMpcPlanner:
    return GocMpcPlanner(
        registry.create("waypoint", "slsqp"),
        registry.create("timing", "varpro"),
        registry.create("horizon", "piqp"),
    )


@pytest.mark.slow
def test_an_episode_reports_the_arm_that_stopped_following() -> None:
    task = load_task("block_stacking")
    result = run_episode(StuckArm(1, after=1.0), GroundTruth(), planner(), task, 0, 8.0)
    faults = [e for e in result.events if e["type"] == "tracking_fault"]
    assert faults and {f["agent"] for f in faults} == {1}
    assert faults[0]["since"] >= 1.0
    m = result.metrics
    assert m["tracking_faults"] == len(faults)
    assert not m["success"]
    assert "did not follow its command" in m["reason"] and repr(task.agents[1].name) in m["reason"]


@pytest.mark.slow
def test_an_arm_that_follows_has_no_fault() -> None:
    task = load_task("block_stacking")
    world = registry.create("env", "kinematic")
    result = run_episode(world, GroundTruth(), planner(), task, 0, 40.0)
    m = result.metrics
    assert m["success"], m["reason"]
    # it follows every step exactly; the re-plans at progressions move the plan for less
    # than a lookahead, less than the fraction of a window
    assert m["tracking_faults"] == 0
    assert not [e for e in result.events if e["type"] == "tracking_fault"]


def test_an_arm_that_swings_off_its_path_is_a_fault_though_it_makes_good_its_travel() -> None:
    """Agent 1 jumps 6 cm sideways and back every 8 steps while moving along x as commanded.

    Each command starts where the arm is and keeps its y, so the command sent a lookahead
    (8 steps) before says the arm is where it was then: 6 cm off at every check once
    there is one. Its travel along x is all made good, so only the off-path sign sees it.
    """
    limits = TrackingLimits()
    swing = 0.06
    lag = round(limits.lookahead / DT)
    assert lag == 8  # a half period of the swing: y now and y a lookahead ago always differ
    mon = TrackingMonitor(limits, 2)
    obs = obs_at(0.0, [0.0, 0.0])
    for i in range(60):
        cmd = command_from(obs)
        nxt = obs_at((i + 1) * DT, [obs.q[0, 0] + SPEED * DT, obs.q[1, 0] + SPEED * DT])
        nxt.q[1, 1] += swing * (((i + 1) // lag) % 2)
        mon.update(obs, cmd, nxt)
        obs = nxt
    assert [f.agent for f in mon.faults] == [1]
    fault = mon.faults[0]
    assert fault.error == pytest.approx(swing, rel=1e-9)
    assert fault.progress == pytest.approx(1.0, rel=1e-9)  # not stalled: every x step made good
    assert fault.since == pytest.approx(limits.lookahead)  # the first check that has a command
    assert fault.t == pytest.approx(DT + limits.max_time)
    assert mon.max_error == pytest.approx([0.0, swing], abs=1e-9)

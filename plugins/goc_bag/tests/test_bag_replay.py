"""Recording episodes as ROS 2 bags and replaying them: lossless frames, same decisions."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bag_camera import CameraWorld
from goc_bag.decisions import decisions, same_decisions
from goc_bag.perception import ReplayPerception
from goc_bag.reader import Bag
from goc_bag.topics import Topics
from goc_bag.world import ReplayWorld
from goc_bag.writer import BagRecorder

from goc_framework import registry
from goc_framework.errors import GocError
from goc_framework.experiments.episode import Disturbance, run_episode
from goc_framework.interfaces.planner import CycleOutput
from goc_framework.interfaces.world import Observation
from goc_framework.model.task_file import load_task
from goc_framework.perception.rgbd import RgbdPerception
from goc_framework.perception.sources import GroundTruth

TASK = load_task("block_stacking")
AGENTS = [a.name for a in TASK.agents]


def planner():
    return registry.create(
        "planner",
        "goc_mpc",
        waypoint_solver=registry.create("waypoint", "sqp"),
        timing_solver=registry.create("timing", "varpro"),
        horizon_solver=registry.create("horizon", "piqp"),
    )


def record(path: Path, world, perception, max_time: float = 30.0, **kwargs):
    """Run an episode into a bag; returns the result and every observation the world gave."""
    seen = []
    rec = BagRecorder(path, AGENTS, {"task": TASK.name, "seed": 0}, **kwargs)

    def hook(w, obs):
        seen.append(obs)
        rec.observe(w, obs)

    result = run_episode(world, perception, planner(), TASK, 0, max_time, on_observation=hook)
    stats = rec.close(result.records)
    return result, seen, stats


def replay(path: Path, source: str = "rgbd", **kwargs):
    return run_episode(
        ReplayWorld(str(path), **kwargs), ReplayPerception(source), planner(), TASK, 0, 60.0
    )


def camera_world(mm: bool = True) -> CameraWorld:
    return CameraWorld(quantise_mm=mm)


@pytest.fixture(scope="module")
def rgbd_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("bag") / "rgbd.mcap"
    result, seen, stats = record(path, camera_world(), RgbdPerception())
    return path, result, seen, stats


@pytest.mark.slow
def test_rgbd_replay_makes_the_recorded_decisions(rgbd_bag) -> None:
    path, live, _, stats = rgbd_bag
    assert live.metrics["success"]
    assert stats["bytes"] < 200_000 and stats["frames"] == live.metrics["cycles"] + 1
    rep = replay(path)
    assert same_decisions(decisions(live.records), decisions(rep.records)) == ""
    assert [r.assign for r in rep.records] == [r.assign for r in live.records]
    assert rep.metrics["success"], rep.metrics["reason"]
    assert rep.metrics["world"]["judged_on"] == "truth"  # (stacked cubes hide each other)
    # lossless frames: the perception error is the live run's to the last bit
    assert (
        rep.metrics["perception"]["keypoint_error_per_cycle_m"]
        == (live.metrics["perception"]["keypoint_error_per_cycle_m"])
    )
    assert rep.metrics["total_path_length_m"] == live.metrics["total_path_length_m"]


@pytest.mark.slow
def test_every_recorded_field_reads_back_bit_for_bit(rgbd_bag) -> None:
    path, _, seen, _ = rgbd_bag
    bag = Bag(path, Topics(), AGENTS)
    steps = list(bag.steps())
    bag.close()
    assert len(steps) == len(seen)
    for step, obs in zip(steps[::7], seen[::7], strict=True):
        assert step.t == obs.t
        for got, want in ((step.q, obs.q), (step.qd, obs.qd), (step.closed, obs.gripper_closed)):
            assert np.array_equal(got, want)
        assert step.keypoints.keys() == obs.keypoints.keys()
        assert all(np.array_equal(step.keypoints[k], obs.keypoints[k]) for k in obs.keypoints)
        got, want = step.frames["cameras"]["top"], obs.frames["cameras"]["top"]
        for key in ("rgb", "depth", "segmentation", "intrinsic", "extrinsic"):
            assert np.array_equal(got[key], want[key]), key
        assert got["depth"].dtype == want["depth"].dtype == np.float64
        assert step.frames["objects"].keys() == obs.frames["objects"].keys()


@pytest.mark.slow
def test_float_depth_round_off_leaves_the_decisions_unchanged(tmp_path: Path) -> None:
    path = tmp_path / "f32.mcap"
    live, _, _ = record(path, camera_world(mm=False), RgbdPerception())
    rep = replay(path)
    assert same_decisions(decisions(live.records), decisions(rep.records)) == ""
    a = np.array(live.metrics["perception"]["keypoint_error_per_cycle_m"], float)
    b = np.array(rep.metrics["perception"]["keypoint_error_per_cycle_m"], float)
    assert np.array_equal(np.isnan(a), np.isnan(b))  # the same cycles see nothing
    assert 0 < np.nanmax(np.abs(a - b)) < 1e-7  # float32 depth: differs, by far less than 1 um


def test_ground_truth_replay_of_the_kinematic_world(tmp_path: Path) -> None:
    path = tmp_path / "kin.mcap"
    live, _, stats = record(
        path, registry.create("env", "kinematic"), registry.create("perception", "ground_truth")
    )
    assert stats["frames"] == 0 and stats["bytes"] < 100_000
    rep = replay(path, "ground_truth")
    assert same_decisions(decisions(live.records), decisions(rep.records)) == ""
    assert rep.metrics["success"] and rep.metrics["makespan_s"] == live.metrics["makespan_s"]


class CommandLog:
    """Wraps a planner and keeps every command it sends.

    Args:
        planner: The planner; everything but ``step`` is passed through to it.
    """

    def __init__(self, planner: Any) -> None:
        self.planner = planner
        self.commands: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        """Per cycle, the command's ``(positions, velocities, gripper_close)``."""

    def step(self, obs: Observation) -> CycleOutput:
        """The planner's cycle; its command is kept."""
        out = self.planner.step(obs)
        c = out.command
        self.commands.append((c.positions.copy(), c.velocities.copy(), c.gripper_close.copy()))
        return out

    def __getattr__(self, name: str) -> Any:
        return getattr(self.planner, name)


def test_a_disturbed_live_run_and_its_replay_agree_event_for_event(tmp_path: Path) -> None:
    """Live vs replay of the same code on a fresh bag: independent of any stored decision.

    A kinematic run with a block knocked out of its gripper and an untouched one moved
    (paper Table III's mix) is recorded; its replay must give the same records (every
    event with all its fields, times and violations included; assignment and ``R``) and the
    same commands, cycle for cycle.
    """
    path = tmp_path / "mix.mcap"
    world = registry.create("env", "kinematic")
    mix = [
        Disturbance("knock_out", after_node="grasp", delay=0.5),
        Disturbance(
            "relocate",
            after_node="grasp",
            delay=1.0,
            params={"region": [[-0.3, -0.3], [0.2, 0.3]], "min_shift": 0.2, "clearance": 0.1},
        ),
    ]
    rec = BagRecorder(path, AGENTS, {"task": TASK.name, "seed": 0})
    live_planner = CommandLog(planner())
    live = run_episode(
        world,
        registry.create("perception", "ground_truth"),
        live_planner,
        TASK,
        0,
        30.0,
        disturbances=mix,
        on_observation=rec.observe,
    )
    rec.close(live.records)
    kinds = {e.type for e in live.events}
    assert {"disturbance", "backtrack"} <= kinds, "the run was disturbed and backtracked"
    replay_planner = CommandLog(planner())
    rep = run_episode(
        ReplayWorld(str(path)), ReplayPerception("ground_truth"), replay_planner, TASK, 0, 60.0
    )
    assert len(rep.records) == len(live.records)
    for i, (a, b) in enumerate(zip(live.records, rep.records, strict=True)):
        assert a.t == b.t, i
        assert [e.as_dict() for e in a.events] == [e.as_dict() for e in b.events], i
        assert (a.assign, a.remaining) == (b.assign, b.remaining), i
    for i, (a, b) in enumerate(zip(live_planner.commands, replay_planner.commands, strict=True)):
        assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True)), f"command {i}"
    assert rep.metrics["success"] == live.metrics["success"]


def test_realtime_replay_waits_for_the_recorded_times(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "short.mcap"
    _, seen, _ = record(
        path,
        registry.create("env", "kinematic"),
        registry.create("perception", "ground_truth"),
        max_time=0.4,
    )
    duration = seen[-1].t - seen[0].t
    # a virtual wall clock that only the replay's sleeps advance: the waits add up to the
    # recording's duration exactly, and no step is late
    clock = [0.0]
    slept: list[float] = []

    def sleep(seconds: float) -> None:
        slept.append(seconds)
        clock[0] += seconds

    with monkeypatch.context() as patched:
        patched.setattr("goc_bag.world.time.perf_counter", lambda: clock[0])
        patched.setattr("goc_bag.world.time.sleep", sleep)
        rep = replay(path, "ground_truth", realtime=True)
    assert sum(slept) == pytest.approx(duration, abs=1e-9) and len(slept) == len(seen) - 1
    assert rep.metrics["world"]["late_steps"] == 0
    assert rep.metrics["world"]["realtime"] and rep.metrics["world"]["observations"] == len(seen)
    assert not rep.metrics["success"]
    assert rep.metrics["reason"].startswith("the world's step limit reached")  # the bag ended
    naps: list[float] = []
    monkeypatch.setattr("goc_bag.world.time.sleep", naps.append)
    replay(path, "ground_truth")
    assert naps == []  # as fast as possible: it never waits


def test_missing_optional_topics_are_warnings(tmp_path: Path, caplog) -> None:
    path = tmp_path / "bare.mcap"
    world = camera_world()

    class NoSegmentation(CameraWorld):
        def _frames(self, obs):
            obs = super()._frames(obs)
            del obs.frames["cameras"]["top"]["segmentation"]
            obs.keypoints = {}
            return obs

    bare = NoSegmentation(world.world)
    rec = BagRecorder(path, AGENTS, {"task": TASK.name})
    obs = bare.reset(TASK, 0)
    rec.observe(bare, obs)
    rec.close()
    with caplog.at_level(logging.WARNING):
        bag = Bag(path, Topics(), AGENTS)
    text = caplog.text
    assert "no segmentation" in text and "no true keypoints" in text
    (step,) = list(bag.steps())
    assert "segmentation" not in step.frames["cameras"]["top"] and step.keypoints == {}
    bag.close()
    with pytest.raises(GocError, match="needs segmentation"):
        replay(path, "rgbd")


def test_a_replay_judges_the_goal_with_the_recorded_worlds_slack(tmp_path: Path) -> None:
    world = registry.create("env", "kinematic")
    world.goal_slack = 0.02  # a world whose own verdict accepts 2 cm
    path = tmp_path / "slack.mcap"
    record(path, world, registry.create("perception", "ground_truth"), max_time=0.5)
    replayed = ReplayWorld(str(path))
    replayed.reset(TASK, 0)
    assert replayed.bag.meta["goal_slack"] == 0.02
    assert replayed._goal_tol() == 0.02
    assert ReplayWorld(str(path), goal_tol=0.001)._goal_tol() == 0.001  # an explicit choice
    replayed.close()


class TurningTools:
    """The kinematic world, reporting a tool orientation that turns with time and agent."""

    def __init__(self) -> None:
        self.inner = registry.create("env", "kinematic")

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    @staticmethod
    def rotations(obs: Observation) -> np.ndarray:
        out = []
        for j in range(len(obs.q)):
            a = 0.3 * obs.t + j
            c, s = np.cos(a), np.sin(a)
            out.append(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
        return np.stack(out)

    def reset(self, task: Any, seed: int) -> Observation:
        obs = self.inner.reset(task, seed)
        return Observation(**{**obs.__dict__, "tool_rotations": self.rotations(obs)})

    def step(self, command: Any) -> Observation:
        obs = self.inner.step(command)
        return Observation(**{**obs.__dict__, "tool_rotations": self.rotations(obs)})


@pytest.mark.parametrize("profile", ["goc", "realsense"])
def test_tool_orientations_go_into_tf_and_come_back(tmp_path: Path, profile: str) -> None:
    path = tmp_path / "turning.mcap"
    _, seen, _ = record(path, TurningTools(), GroundTruth(), max_time=0.5, profile=profile)
    # the goc profile's metadata says the tool frames are true; a realsense bag has none,
    # and is told so (as for a real robot's tf)
    bag = Bag(path, Topics(), AGENTS, tool_rotations=None if profile == "goc" else True)
    steps = list(bag.steps())
    assert len(steps) == len(seen)
    for step, obs in zip(steps, seen, strict=True):
        np.testing.assert_allclose(step.rotations, obs.tool_rotations, atol=1e-9)
        np.testing.assert_allclose(step.q, obs.q, atol=1e-9)  # theta from the joints
    bag.close()
    plain = Bag(path, Topics(), AGENTS, tool_rotations=False)
    assert next(iter(plain.steps())).rotations is None
    plain.close()

"""env=ros2 against a fake cell in the test: frames, tf and joint states over DDS loopback.

No robot-sim: the test's own :class:`Bus` publishes what a cell would (built with
``goc_bag.messages``) and decodes what the world publishes. Every wait is bounded; no test
asserts a wall-clock duration.
"""

from __future__ import annotations

import concurrent.futures
import random
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from goc_bag import messages as msg
from goc_bag.topics import optical_frame
from goc_bag.writer import joint_names
from goc_ros2.dds import Bus
from goc_ros2.topics import BOOL, TWIST
from goc_ros2.world import Ros2World

from goc_framework.errors import GocError
from goc_framework.interfaces.world import Command
from goc_framework.model.task_file import load_task

CAMERA = "cam0"
MS = 1_000_000
S0 = 1_700_000_000 * 1_000_000_000  # a driver's wall-clock epoch [ns]
PERIOD = 50 * MS
WAIT_S = 20.0
"""Longest wait of any step of a test [s] (a bound, never asserted)."""
K = np.array([[8.0, 0.0, 4.0], [0.0, 8.0, 4.0], [0.0, 0.0, 1.0]])
CAMERA_POSE = np.array([[1.0, 0, 0, 0.1], [0, -1.0, 0, 0.2], [0, 0, -1.0, 1.5]])
"""The camera's optical frame in the world: looking straight down from 1.5 m."""


def wait_for(condition: Callable[[], bool], what: str, timeout_s: float = WAIT_S) -> None:
    """Poll ``condition`` until it holds (bounded: fails the test naming ``what``)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


class FakeCell:
    """A ROS 2 cell on the test's side of the wire (RealSense topic names, one camera)."""

    def __init__(self, domain: int, agents: list[str]) -> None:
        self.bus = Bus(domain, loopback=True)
        self.agents = agents
        base = f"/camera/{CAMERA}"
        self.topics = {
            "color": f"{base}/color/image_raw",
            "depth": f"{base}/aligned_depth_to_color/image_raw",
            "info": f"{base}/color/camera_info",
        }
        self.color = self.bus.publisher(self.topics["color"], msg.IMAGE, qos="sensor")
        self.depth = self.bus.publisher(self.topics["depth"], msg.IMAGE, qos="sensor")
        self.info = self.bus.publisher(self.topics["info"], msg.CAMERA_INFO, qos="sensor")
        self.joints = self.bus.publisher("/joint_states", msg.JOINT_STATE, qos="reliable")
        self.static = self.bus.publisher("/tf_static", msg.TF, qos="latched")
        self.twists = {
            a: self.bus.subscribe(f"/{a}/servo_node/delta_twist_cmds", TWIST, qos="reliable")
            for a in agents
        }
        self.grippers = {
            a: self.bus.subscribe(f"/{a}/goc/gripper_cmd", BOOL, qos="reliable") for a in agents
        }
        self.received: dict[str, list[Any]] = {a: [] for a in agents}
        frame = optical_frame(CAMERA)
        self.static.publish(msg.tf_message([msg.transform("world", frame, CAMERA_POSE, S0)]))

    def matched(self) -> bool:
        """Whether the world's readers and writers have matched this cell's endpoints."""
        pubs = (self.color, self.depth, self.info, self.joints)
        return all(p.matched for p in pubs) and all(s.matched for s in self.twists.values())

    def state(self, stamp: int, q: np.ndarray) -> None:
        """Publish every agent's ``q`` (``(M, 4)``) on ``/joint_states`` at ``stamp``."""
        pos = np.concatenate([[*row, 0.0] for row in q])
        self.joints.publish(msg.joint_state(joint_names(self.agents), pos, 0 * pos, stamp))

    def color_frame(self, stamp: int, value: int) -> None:
        """Publish an 8x8 colour frame filled with ``value`` at ``stamp``."""
        rgb = np.full((8, 8, 3), value, np.uint8)
        self.color.publish(msg.image(rgb, "rgb8", stamp, optical_frame(CAMERA)))
        self.info.publish(msg.camera_info(K, (8, 8), stamp, optical_frame(CAMERA)))

    def depth_frame(self, stamp: int) -> None:
        """Publish an 8x8 depth frame (1 m, 16UC1) at ``stamp``."""
        depth = msg.depth_image(np.ones((8, 8)), "16UC1", stamp, optical_frame(CAMERA))
        self.depth.publish(depth)

    def frame_set(self, stamp: int, q: np.ndarray, value: int) -> None:
        """A complete frame set: the state, colour at ``stamp``, depth 6 ms after it."""
        self.state(stamp, q)
        self.color_frame(stamp, value)
        self.depth_frame(stamp + 6 * MS)

    def twists_of(self, agent: str, count: int) -> list[Any]:
        """The first ``count`` twists the world sent ``agent`` (waits for them, bounded)."""

        def enough() -> bool:
            self.received[agent] += [m for m, _ in self.twists[agent].take()]
            return len(self.received[agent]) >= count

        wait_for(enough, f"{count} twist(s) for {agent}")
        return self.received[agent][:count]

    def close(self) -> None:
        self.bus.close()


Q0 = np.array([[0.10, -0.30, 0.25, 0.0], [0.05, 0.30, 0.30, 0.2]])


@pytest.fixture
def task():
    return load_task("block_stacking")


@pytest.fixture
def domain():
    return random.randint(100, 232)


@pytest.fixture
def cell(domain, task):
    made = FakeCell(domain, [a.name for a in task.agents])
    yield made
    made.close()


def make_world(domain: int, **params: Any) -> Ros2World:
    defaults = {"domain_id": domain, "loopback": True, "frame_timeout": 5.0}
    defaults |= {"startup_timeout": WAIT_S}
    return Ros2World(**(defaults | params))


def in_thread(fn: Callable[[], Any]) -> concurrent.futures.Future:
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=1)
    future = pool.submit(fn)
    pool.shutdown(wait=False)
    return future


def start(world: Ros2World, cell: FakeCell, task) -> tuple[Any, int]:
    """Reset ``world`` on ``cell``'s first frame set (a lone colour frame after it)."""
    future = in_thread(lambda: world.reset(task, 0))
    wait_for(cell.matched, "the world to match the cell's endpoints")
    cell.frame_set(S0, Q0, value=10)
    cell.state(S0 + PERIOD, Q0)
    cell.color_frame(S0 + PERIOD, value=99)  # no depth frame: never paired, never used
    return future.result(timeout=WAIT_S), S0


def command(q: np.ndarray, delta: np.ndarray, dt: float = 0.05) -> Command:
    positions = np.stack([q + delta, q + 2 * delta])
    return Command(dt, positions, np.zeros_like(positions), np.array([False, True]))


def test_reset_returns_the_first_observation_paired_by_stamp(cell, task, domain):
    world = make_world(domain, cameras=None)  # found on the bus
    try:
        obs, _ = start(world, cell, task)
        assert obs.t == 0.0
        np.testing.assert_array_equal(obs.q, Q0)
        cam = obs.frames["cameras"][CAMERA]
        assert (cam["rgb"] == 10).all()  # the paired frame, not the lone colour frame
        np.testing.assert_allclose(cam["depth"], 1.0)
        np.testing.assert_allclose(cam["intrinsic"], K)
        r, t = CAMERA_POSE[:, :3], CAMERA_POSE[:, 3]
        np.testing.assert_allclose(cam["extrinsic"], np.hstack([r.T, (-r.T @ t)[:, None]]))
        assert obs.tool_rotations is None
    finally:
        world.close()


def test_step_publishes_the_twist_to_the_next_sample(cell, task, domain):
    world = make_world(domain, cameras=[CAMERA])
    try:
        obs, s0 = start(world, cell, task)
        delta = np.array([[0.01, -0.02, 0.005, 0.1], [0.0, 0.0, -0.01, -0.05]])
        future = in_thread(lambda: world.step(command(obs.q, delta)))
        twists = {a: cell.twists_of(a, 1)[0] for a in cell.agents}
        for j, agent in enumerate(cell.agents):
            tw = twists[agent]
            assert msg.stamp_ns(tw) == s0  # answers the observation at s0
            assert tw.header.frame_id == "world"
            lin, ang = tw.twist.linear, tw.twist.angular
            np.testing.assert_allclose([lin.x, lin.y, lin.z], delta[j, :3] / 0.05)
            np.testing.assert_allclose([ang.x, ang.y, ang.z], [delta[j, 3] / 0.05, 0.0, 0.0])
        gripper = [m.data for m, _ in cell.grippers["right"].take()]
        cell.frame_set(s0 + 2 * PERIOD, Q0 + delta, value=20)
        nxt = future.result(timeout=WAIT_S)
        assert nxt.t == pytest.approx(0.1)
        np.testing.assert_allclose(nxt.q, Q0 + delta)
        assert (nxt.frames["cameras"][CAMERA]["rgb"] == 20).all()
        assert gripper in ([], [True])  # reliable, usually already here
    finally:
        world.close()


def test_frames_faster_than_the_planner_are_skipped_and_the_newest_used(cell, task, domain):
    world = make_world(domain, cameras=[CAMERA])
    try:
        obs, s0 = start(world, cell, task)
        for k in (2, 3, 4):
            cell.frame_set(s0 + k * PERIOD, Q0 + 0.01 * k, value=10 * k)
        colour = world.link.subscriptions[cell.topics["color"]]
        depth = world.link.subscriptions[cell.topics["depth"]]
        joints = world.link.subscriptions["/joint_states"]
        wait_for(
            lambda: colour.received >= 5 and depth.received >= 4 and joints.received >= 5,
            "the world to receive the frames",
        )
        nxt = world.step(command(obs.q, np.zeros((2, 4))))
        assert (nxt.frames["cameras"][CAMERA]["rgb"] == 40).all()
        np.testing.assert_allclose(nxt.q, Q0 + 0.04)
        info = world.evaluate().info
        assert info["frames_used"] == 2
        assert info["frames_skipped"] == 2
        assert info["latency_s"]["n"] == 1
        assert info["messages_lost"] == 0
        assert info["judged_on"] == "graph"
    finally:
        world.close()


def test_the_watchdog_stops_every_arm_and_ends_the_episode(cell, task, domain):
    world = make_world(domain, cameras=[CAMERA], frame_timeout=0.3)
    try:
        obs, _ = start(world, cell, task)
        delta = np.full((2, 4), 0.01)
        world.step(command(obs.q, delta))  # no frame follows
        assert world.episode_over
        verdict = world.evaluate()
        assert not verdict.success
        assert verdict.reason.startswith(
            "watchdog: no fresh observation within 0.3 s since t=0.000 s"
        )
        assert verdict.info["watchdog"][0]["t"] == 0.0
        stops = {a: cell.twists_of(a, 2)[-1] for a in cell.agents}  # the command, the stop
        for tw in stops.values():
            lin, ang = tw.twist.linear, tw.twist.angular
            assert [lin.x, lin.y, lin.z, ang.x, ang.y, ang.z] == [0.0] * 6
        link = world.link
        published = {t: p.published for t, p in link.publishers.items()}
        again = world.step(command(obs.q, delta))  # the episode is over: nothing goes out
        assert again.t == obs.t
        assert {t: p.published for t, p in link.publishers.items()} == published
        world.close()  # the arms were stopped: close sends nothing either
        assert {t: p.published for t, p in link.publishers.items()} == published
    finally:
        world.close()


def test_close_stops_the_arms_after_an_unfinished_episode(cell, task, domain):
    world = make_world(domain, cameras=[CAMERA])
    try:
        obs, s0 = start(world, cell, task)
        delta = np.full((2, 4), 0.01)
        future = in_thread(lambda: world.step(command(obs.q, delta)))
        cell.twists_of("left", 1)
        cell.frame_set(s0 + 2 * PERIOD, Q0 + delta, value=20)
        future.result(timeout=WAIT_S)
    finally:
        world.close()
    stop = cell.twists_of("left", 2)[1]
    assert stop.twist.linear.x == 0.0 and stop.twist.angular.x == 0.0
    assert msg.stamp_ns(stop) == s0 + 2 * PERIOD


def test_a_start_up_timeout_names_what_never_arrived(cell, task, domain):
    world = make_world(domain, cameras=[CAMERA], startup_timeout=0.5)
    try:
        with pytest.raises(GocError) as err:
            world.reset(task, 0)
    finally:
        world.close()
    text = str(err.value)
    assert "no complete observation within 0.5 s" in text
    for topic in ("/joint_states", cell.topics["color"], cell.topics["depth"], cell.topics["info"]):
        assert topic in text
    assert "/tf_static" not in text  # the latched camera pose did arrive


def test_a_recorded_session_replays(cell, task, domain, tmp_path):
    from goc_bag.world import ReplayWorld

    path = tmp_path / "session"
    world = make_world(domain, cameras=[CAMERA], record=str(path))
    try:
        obs, s0 = start(world, cell, task)
        future = in_thread(lambda: world.step(command(obs.q, np.zeros((2, 4)))))
        cell.twists_of("left", 1)
        cell.frame_set(s0 + 2 * PERIOD, Q0 + 0.01, value=20)
        future.result(timeout=WAIT_S)
        assert not path.exists()  # written beside it until the session closes
    finally:
        world.close()
    replay = ReplayWorld(str(path), profile="realsense")
    try:
        first = replay.reset(task, 0)
        np.testing.assert_array_equal(first.q, Q0)
        assert (first.frames["cameras"][CAMERA]["rgb"] == 10).all()
        second = replay.step(command(first.q, np.zeros((2, 4))))
        assert second.t == pytest.approx(0.1)
        topics = {c.topic for c in replay.bag.reader.connections}
        assert {"/left/servo_node/delta_twist_cmds", "/goc/graph", "/goc/scene"} <= topics
    finally:
        replay.close()


def test_bad_parameters_name_their_key(domain):
    from goc_framework.errors import ConfigError

    with pytest.raises(ConfigError, match="command="):
        Ros2World(domain_id=domain, command="velocity")
    with pytest.raises(ConfigError, match="frame_timeout"):
        Ros2World(domain_id=domain, frame_timeout=0)
    with pytest.raises(ConfigError, match="cameras"):
        Ros2World(domain_id=domain, cameras=[1, 2])


def test_the_cells_verdict_judges_where_it_publishes_one(cell, task, domain):
    world = make_world(domain, cameras=[CAMERA], frame_timeout=0.3)
    verdicts = cell.bus.publisher("/goc/cell_verdict", "std_msgs/msg/String", qos="reliable")
    try:
        start(world, cell, task)
        wait_for(lambda: verdicts.matched > 0, "the world to match the verdict topic")
        verdicts.publish(msg.string('{"success": false, "reason": "red is off the goal"}'))
        subscription = world.link.subscriptions["/goc/cell_verdict"]
        wait_for(lambda: subscription.received >= 1, "the world to receive the verdict")
        verdict = world.evaluate()
        assert (verdict.success, verdict.reason) == (False, "red is off the goal")
        assert verdict.info["judged_on"] == "cell"
    finally:
        world.close()


def test_approach_arms_turn_about_the_tool_y_axis_and_angles_wrap():
    from goc_bag.arms import rotation_of
    from goc_ros2.commands import arm_command

    rot = rotation_of(0.3, "approach", yaw=0.7)
    q = np.array([0.1, 0.2, 0.3, np.pi - 0.01])
    positions = np.array([[[0.1, 0.2, 0.3, -np.pi + 0.01]]])  # +0.02 rad across the cut
    sent = arm_command(
        Command(0.05, positions, 0 * positions, np.array([True])), 0, q, rot, "approach", 7, "w"
    )
    ang = sent.twist.twist.angular
    np.testing.assert_allclose([ang.x, ang.y, ang.z], 0.02 / 0.05 * rot[:, 1], atol=1e-9)
    o = sent.pose.pose.orientation
    target = msg.rotation(np.array([o.x, o.y, o.z, o.w]))
    np.testing.assert_allclose(target, rotation_of(-np.pi + 0.01, "approach", yaw=0.7), atol=1e-9)
    assert sent.gripper.data is True

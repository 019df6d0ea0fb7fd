"""`goc robot-sim`: the kinematic world served as a ROS 2 cell on loopback DDS.

Every test runs robot-sim as a child process on a random domain (100..232), waits only in
bounded loops, counts steps and samples (never wall-clock durations) and kills the child in
a ``finally``.
"""

from __future__ import annotations

import itertools
import json
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from goc_bag import messages as msg
from goc_bag.arms import rotation_of
from goc_ros2.command_inbox import CommandInbox, pose_target, twist_velocity
from goc_ros2.dds import Bus, Subscription
from goc_ros2.sim_settings import Settings
from goc_ros2.topics import BOOL, CLOCK, TWIST

DT = 0.05
DT_NS = 50_000_000
AGENTS = ("left", "right")
JOINTS = [f"{a}/{axis}" for a in AGENTS for axis in ("x", "y", "z", "theta", "gripper")]
CAMERA = {
    "/camera/front/color/image_raw": msg.IMAGE,
    "/camera/front/aligned_depth_to_color/image_raw": msg.IMAGE,
    "/camera/front/color/camera_info": msg.CAMERA_INFO,
}
VELOCITY = {"left": (0.04, 0.0, 0.0, 0.2), "right": (0.0, -0.03, 0.02, 0.0)}
"""Per arm (vx, vy, vz [m/s], theta rate [rad/s]): within one step of the kinematic
world's acceleration limits, so every step moves by exactly v dt."""
WAIT_S = 30.0
"""Longest any phase waits for what it expects [s] (a bound, never asserted)."""


# --- helpers ----------------------------------------------------------------------------


@pytest.fixture
def domain() -> int:
    return random.randint(100, 232)


@pytest.fixture
def bus(domain: int) -> Iterator[Bus]:
    with Bus(domain, loopback=True) as b:
        yield b


def start(tmp_path: Path, domain: int, *extra: str) -> subprocess.Popen[bytes]:
    """``goc robot-sim`` on the kinematic world with cameras, output into tmp_path/log."""
    args = [
        "robot-sim",
        "env=kinematic",
        "env.cameras=true",
        "task=block_stacking",
        "max_time=600",
        "robot_sim.loopback=true",
        f"robot_sim.domain_id={domain}",
        f"hydra.run.dir={tmp_path / 'run'}",
        *extra,
    ]
    log = (tmp_path / "log").open("wb")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "goc_framework.cli", *args],
        stdout=log,
        stderr=subprocess.STDOUT,
        cwd=tmp_path,
        env=env,
    )


def stop(proc: subprocess.Popen[bytes]) -> None:
    """Kill the child if it still runs (the ``finally`` of every test)."""
    if proc.poll() is None:
        proc.kill()
        proc.wait(timeout=10)


def terminate(proc: subprocess.Popen[bytes]) -> int:
    """SIGTERM, then the exit status (bounded wait)."""
    proc.send_signal(signal.SIGTERM)
    return proc.wait(timeout=30)


class Watch:
    """Subscriptions of the cell's topics, collecting every sample."""

    def __init__(self, bus: Bus, topics: dict[str, str], qos: str = "reliable") -> None:
        self.bus = bus
        self.subs: dict[str, Subscription] = {
            t: bus.subscribe(t, kind, qos="latched" if t == "/tf_static" else qos)
            for t, kind in topics.items()
        }
        self.got: dict[str, list[Any]] = {t: [] for t in topics}

    def pump(self, timeout_s: float = 0.02) -> None:
        self.bus.wait(self.subs.values(), timeout_s)
        for t, sub in self.subs.items():
            self.got[t] += [m for m, _ in sub.take()]

    def until(
        self, done: Callable[[], bool], each: Callable[[], None] | None = None, what: str = ""
    ) -> None:
        deadline = time.monotonic() + WAIT_S
        while not done():
            if each is not None:
                each()
            assert time.monotonic() < deadline, f"robot-sim: waited in vain for {what}"
            self.pump()


def stamps(messages: list[Any]) -> list[int]:
    """Header stamps [ns]; a TFMessage's is its transforms' (which must agree)."""
    out = []
    for m in messages:
        if hasattr(m, "transforms"):
            (stamp,) = {msg.stamp_ns(t) for t in m.transforms}
            out.append(stamp)
        else:
            out.append(msg.stamp_ns(m))
    return out


def steady(ts: list[int]) -> bool:
    """Whether the stamps go up by exactly one control period each."""
    return all(b - a == DT_NS for a, b in itertools.pairwise(ts))


def positions(states: list[Any]) -> np.ndarray:
    return np.array([np.asarray(s.position, float) for s in states])


def twist(agent: str, stamp: int) -> Any:
    vx, vy, vz, rate = VELOCITY[agent]
    vec = msg.T["geometry_msgs/msg/Vector3"]
    body = msg.T["geometry_msgs/msg/Twist"](
        linear=vec(x=vx, y=vy, z=vz), angular=vec(x=rate, y=0.0, z=0.0)
    )
    return msg.T[TWIST](header=msg.header(stamp, "world"), twist=body)


def publishers(bus: Bus) -> tuple[dict[str, Any], dict[str, Any]]:
    twists = {a: bus.publisher(f"/{a}/servo_node/delta_twist_cmds", TWIST) for a in AGENTS}
    grippers = {a: bus.publisher(f"/{a}/goc/gripper_cmd", BOOL) for a in AGENTS}
    return twists, grippers


def moving_steps(states: list[Any]) -> int:
    """The longest run of consecutive steps in which every arm moved by exactly v dt."""
    want = np.concatenate([[*VELOCITY[a], 0.0] for a in AGENTS]) * DT
    pos, ts = positions(states), stamps(states)
    best = run = 0
    for k in range(1, len(states)):
        exact = ts[k] - ts[k - 1] == DT_NS and np.allclose(pos[k] - pos[k - 1], want, atol=1e-9)
        run = run + 1 if exact else 0
        best = max(best, run)
    return best


def still_tail(states: list[Any]) -> int:
    """How many of the last samples have the last sample's joint positions (within 1e-9)."""
    pos = positions(states)
    if len(pos) == 0:
        return 0
    same = np.all(np.abs(pos - pos[-1]) <= 1e-9, axis=1)
    return len(same) - int(np.flatnonzero(~same)[-1]) - 1 if not same.all() else len(same)


# --- tests --------------------------------------------------------------------------------


def test_twist_and_pose_read_theta_as_the_world_side_writes_it() -> None:
    vec, rate = msg.T["geometry_msgs/msg/Vector3"], 0.7
    for convention, theta, yaw in (("goc", 0.3, 0.0), ("approach", -0.4, 1.1)):
        rot = rotation_of(theta, convention, yaw)
        axis = np.eye(3)[0] if convention == "goc" else rot[:, 1]
        body = msg.T["geometry_msgs/msg/Twist"](
            linear=vec(x=0.1, y=-0.2, z=0.3), angular=vec(*(rate * axis))
        )
        message = msg.T[TWIST](header=msg.header(0, "world"), twist=body)
        v = twist_velocity(message, rot, convention)
        np.testing.assert_allclose(v, [0.1, -0.2, 0.3, rate], atol=1e-12)
        qx, qy, qz, qw = msg.quaternion(rot)
        pose = msg.T["geometry_msgs/msg/PoseStamped"](
            header=msg.header(0, "world"),
            pose=msg.T["geometry_msgs/msg/Pose"](
                position=msg.T["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=3.0),
                orientation=msg.T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
            ),
        )
        # theta comes back as the turn nearest the arm's present theta
        q = pose_target(pose, theta + 2 * np.pi - 0.1, convention)
        np.testing.assert_allclose(q, [1.0, 2.0, 3.0, theta + 2 * np.pi], atol=1e-9)


def test_commands_in_another_frame_or_not_finite_are_ignored(bus: Bus) -> None:
    inbox = CommandInbox(bus, Settings().topic_set(), AGENTS)
    arm = inbox.arms[0]
    bad = twist("left", 7)
    bad.header.frame_id = "left/tool"
    inbox._keep(arm, "twist", bad, 1)
    nan = twist("left", 7)
    nan.twist.linear.x = float("nan")
    inbox._keep(arm, "twist", nan, 2)
    assert arm.twist is None and not inbox.answered(7)
    inbox._keep(arm, "twist", twist("left", 7), 3)
    assert arm.twist is not None and arm.twist.stamp_ns == 7 and 7 in arm.answered


def test_settings_are_checked_by_key() -> None:
    assert Settings.from_config({}).sim_time is None
    with pytest.raises(Exception, match=r"robot_sim\.hold_timeout must be"):
        Settings.from_config({"hold_timeout": 0})
    with pytest.raises(Exception, match=r"robot_sim\.profile="):
        Settings.from_config({"profile": "nope"})
    with pytest.raises(Exception, match=r"robot_sim\.sim_time must be auto, true or false"):
        Settings.from_config({"sim_time": "sometimes"})
    with pytest.raises(Exception, match="unknown robot_sim key"):
        Settings.from_config({"nope": 1})


def test_config_lists_every_key_and_topic() -> None:
    import dataclasses

    import goc_ros2.conf
    import yaml
    from goc_bag.topics import Topics
    from goc_ros2.topics import CellTopics, CommandTopics

    text = (Path(goc_ros2.conf.__file__).parent / "goc_robot_sim.yaml").read_text()
    node = yaml.safe_load(text)["robot_sim"]
    assert set(node) == set(Settings.__dataclass_fields__)
    fields = [*dataclasses.fields(Topics), *dataclasses.fields(CommandTopics)]
    assert list(node["topics"]) == [*(f.name for f in fields), "clock"]
    settings = Settings.from_config({**node, "max_time": 1.0})
    assert settings.topic_set() == CellTopics.from_config({}, "realsense")
    moved = Settings.from_config({"topics": {"twist": "/{agent}/twist"}}).topic_set()
    assert moved.commands.of("twist", "left") == "/left/twist"


def test_bad_config_exits_2_with_one_message(tmp_path: Path) -> None:
    proc = start(tmp_path, 100, "robot_sim.domain_id=999")
    try:
        assert proc.wait(timeout=60) == 2
    finally:
        stop(proc)
    out = (tmp_path / "log").read_text()
    assert "error: robot_sim.domain_id must be an integer" in out
    assert "Traceback" not in out


def test_real_time_cell_publishes_moves_holds_and_ends_on_sigterm(
    tmp_path: Path, domain: int, bus: Bus
) -> None:
    topics = {
        "/joint_states": msg.JOINT_STATE,
        "/tf": msg.TF,
        "/tf_static": msg.TF,
        **CAMERA,
    }
    watch = Watch(bus, topics)
    twists, grippers = publishers(bus)
    proc = start(tmp_path, domain)
    try:
        joints = watch.got["/joint_states"]
        # --- what the cell publishes, every control period, stamped with the world time
        watch.until(
            lambda: len(joints) >= 10 and all(watch.got[t] for t in topics), what="every topic"
        )
        assert list(joints[-1].name) == JOINTS
        ts = stamps(joints)
        assert steady(ts), ts
        for topic in ("/tf", *CAMERA):
            got = stamps(watch.got[topic])
            assert steady(got), topic
            assert set(got) & set(ts), topic
        (static,) = watch.got["/tf_static"][:1]
        assert [(t.header.frame_id, t.child_frame_id) for t in static.transforms] == [
            ("world", "front_color_optical_frame")
        ]
        tools = {t.child_frame_id for t in watch.got["/tf"][-1].transforms}
        assert tools == {"left/tool", "right/tool"}
        color = watch.got["/camera/front/color/image_raw"][-1]
        depth = watch.got["/camera/front/aligned_depth_to_color/image_raw"][-1]
        info = watch.got["/camera/front/color/camera_info"][-1]
        assert (color.encoding, depth.encoding) == ("rgb8", "16UC1")
        assert color.header.frame_id == info.header.frame_id == "front_color_optical_frame"
        assert (info.height, info.width) == (color.height, color.width)
        start_pos = positions(joints[-1:])[0]

        # --- twists move each arm by v dt per step; Bool true closes the right gripper
        def send() -> None:
            stamp = msg.stamp_ns(joints[-1])
            for a in AGENTS:
                twists[a].publish(twist(a, stamp))
                grippers[a].publish(msg.T[BOOL](data=a == "right"))

        first = len(joints)
        watch.until(lambda: moving_steps(joints[first:]) >= 12, send, "the arms to move")
        moved = positions(joints[-1:])[0] - start_pos
        assert moved[JOINTS.index("left/x")] > 0.0 and moved[JOINTS.index("right/y")] < 0.0
        assert moved[JOINTS.index("left/theta")] > 0.0
        assert joints[-1].position[JOINTS.index("right/gripper")] == 1.0
        assert joints[-1].position[JOINTS.index("left/gripper")] == 0.0

        # --- no more commands: after hold_timeout the arms hold still
        quiet = len(joints)
        watch.until(lambda: still_tail(joints[quiet:]) >= 15, what="the arms to hold")
        held = positions(joints[-15:])
        assert np.all(np.abs(held - held[-1]) <= 1e-9)

        # --- SIGTERM ends the episode: exit 0 and the world's verdict
        seen = len(joints)
        assert terminate(proc) == 0
    finally:
        stop(proc)
    verdict = json.loads((tmp_path / "run" / "verdict.json").read_text())
    assert verdict["ended"] == "signal" and verdict["sim_time"] is False
    assert verdict["success"] is False and verdict["reason"]
    assert verdict["steps"] >= seen - 1
    # a stall before the first twist and one after the last
    assert all(n >= 2 for n in verdict["holds_by_agent"].values()), verdict
    log = (tmp_path / "log").read_text()
    assert "left: no fresh command" in log and "right: no fresh command" in log


def test_sim_time_steps_in_lockstep_with_the_answers(tmp_path: Path, domain: int, bus: Bus) -> None:
    watch = Watch(bus, {"/joint_states": msg.JOINT_STATE, "/clock": CLOCK})
    twists, _ = publishers(bus)
    proc = start(
        tmp_path,
        domain,
        "env.cameras=false",
        "robot_sim.sim_time=true",
        "robot_sim.command_timeout=3",
    )
    answered: list[int] = []
    try:
        joints = watch.got["/joint_states"]

        def answer() -> None:  # each observation once, at an uneven delay
            if joints and msg.stamp_ns(joints[-1]) not in answered:
                time.sleep(random.uniform(0.0, 0.03))
                stamp = msg.stamp_ns(joints[-1])
                for a in AGENTS:
                    twists[a].publish(twist(a, stamp))
                answered.append(stamp)

        watch.until(lambda: len(answered) >= 15, answer, "15 observations")
        watch.until(lambda: len(joints) > len(answered), what="the last answer's step")
        assert moving_steps(joints[-15:]) == 14  # each answered step moved exactly v dt
        ts = stamps(joints)
        assert steady(ts), ts
        clock = [m.clock.sec * 10**9 + m.clock.nanosec for m in watch.got["/clock"]]
        assert set(ts) <= set(clock)
        seen = len(joints)
        watch.pump(0.3)  # not answered: the cell waits (command_timeout 3 s)
        assert len(joints) == seen
        assert terminate(proc) == 0
    finally:
        stop(proc)
    verdict = json.loads((tmp_path / "run" / "verdict.json").read_text())
    assert verdict["sim_time"] is True and verdict["ended"] == "signal"
    # the first observation may go out before the test's readers match: one timeout then
    assert verdict["timeouts"] <= 1
    assert verdict["steps"] == len(answered) + verdict["timeouts"]

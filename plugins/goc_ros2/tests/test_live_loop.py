"""GoC-MPC live across processes: ``goc robot-sim`` (the kinematic world on the wire) and
``goc run env=ros2`` (the planner), on loopback DDS.

Oracles: the same task run in one process (the same world, camera and perception) makes the
same decisions within one cycle; the simulated cell's own verdict on its true state; what
the test itself reads off the wire (the planner's stop command, the cell's held joints);
and a replay of the recorded session through goc-bag.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from goc_ros2.dds import Bus

GOC = [sys.executable, "-m", "goc_framework.cli"]
DT = 0.05
"""The kinematic world's control period [s]."""
PERCEPTION = ["perception=rgbd", "perception.segmenter=color"]
WAIT_S = 120.0
"""Longest any process of a test may run [s] (a hang fails the test, never blocks it)."""


def domain() -> int:
    return random.randint(100, 232)


def start(*args: str, cwd: Path) -> subprocess.Popen[str]:
    env = dict(os.environ, HYDRA_FULL_ERROR="0", PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [*GOC, *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )


@contextmanager
def running(*procs: subprocess.Popen[str]) -> Iterator[None]:
    try:
        yield
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.communicate(timeout=30)


def finish(proc: subprocess.Popen[str], timeout: float = WAIT_S) -> tuple[int, str]:
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        pytest.fail(f"{proc.args} still running after {timeout} s: {err[-2000:]}")
    return proc.returncode, err


def robot_sim(tmp: Path, dom: int, seed: int = 0, *extra: str) -> subprocess.Popen[str]:
    return start(
        "robot-sim",
        "env=kinematic",
        "task=block_stacking",
        f"seed={seed}",
        "robot_sim.loopback=true",
        f"robot_sim.domain_id={dom}",
        f"hydra.run.dir={tmp / 'sim'}",
        *extra,
        cwd=tmp,
    )


def planner(tmp: Path, dom: int, *extra: str) -> subprocess.Popen[str]:
    return start(
        "run",
        "env=ros2",
        "task=block_stacking",
        "env.loopback=true",
        f"env.domain_id={dom}",
        *PERCEPTION,
        f"hydra.run.dir={tmp / 'live'}",
        *extra,
        cwd=tmp,
    )


def events(run_dir: Path) -> list[tuple[str, str, float]]:
    data = json.loads((run_dir / "events.json").read_text())
    return [
        (e["type"], str(e.get("node")), float(e["t"]))
        for e in data
        if e["type"] in ("progress", "backtrack", "reassign")
    ]


def in_process(tmp: Path, seed: int = 0) -> list[tuple[str, str, float]]:
    res = subprocess.run(
        [
            *GOC,
            "run",
            "env=kinematic",
            "env.cameras=true",
            "task=block_stacking",
            f"seed={seed}",
            *PERCEPTION,
            f"hydra.run.dir={tmp / 'in_process'}",
        ],
        cwd=tmp,
        capture_output=True,
        text=True,
        timeout=WAIT_S,
    )
    assert res.returncode == 0, res.stderr
    return events(tmp / "in_process")


@pytest.mark.slow
def test_block_stacking_across_processes_decides_as_in_one(tmp_path: Path) -> None:
    # on sim time (/clock) the cell steps when the planner has answered, so a loaded machine
    # delays the run but not its decisions (in real time a late command holds an arm for a
    # frame: the kill tests below run in real time)
    dom = domain()
    sim = robot_sim(tmp_path, dom, 0, "robot_sim.sim_time=true")
    live = planner(tmp_path, dom, f"env.record={tmp_path / 'session'}")
    with running(sim, live):
        code, err = finish(live)
        assert code == 0, err[-3000:]
        sim.send_signal(signal.SIGTERM)
        sim_code, sim_err = finish(sim)
    assert sim_code == 0, sim_err[-3000:]
    metrics = json.loads((tmp_path / "live" / "metrics.json").read_text())
    verdict = json.loads((tmp_path / "sim" / "verdict.json").read_text())
    assert metrics["success"], metrics["reason"]
    assert metrics["world"]["judged_on"] == "cell" and verdict["success"], verdict["reason"]
    latency = metrics["world"]["latency_s"]
    assert 0 < latency["p50"] <= latency["p99"] <= latency["max"]
    # the same decisions as one process makes, each within one cycle of it
    want, got = in_process(tmp_path), events(tmp_path / "live")
    assert [e[:2] for e in got] == [e[:2] for e in want]
    assert max(abs(g[2] - w[2]) for g, w in zip(got, want, strict=True)) <= DT + 1e-6
    # the session's bag replays and completes the graph
    res = subprocess.run(
        [
            *GOC,
            "run",
            "perception=replay",
            f"replay.path={tmp_path / 'session'}",
            "replay.profile=realsense",
            "replay.perception=rgbd",
            "replay.perception_params={segmenter: color}",
            f"hydra.run.dir={tmp_path / 'replay'}",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=WAIT_S,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    replayed = json.loads((tmp_path / "replay" / "metrics.json").read_text())
    assert replayed["success"] and replayed["planner_status"] == "done", replayed["reason"]
    # the bag carries the live planner's decisions: the replay compares its own with them
    times = replayed["world"]["node_times"]
    assert set(times) == {e[1] for e in got if e[0] == "progress"}
    assert all(abs(v["delta_s"]) <= DT + 1e-6 for v in times.values()), times


def twists_of(bus: Bus, agent: str) -> Any:
    return bus.subscribe(f"/{agent}/servo_node/delta_twist_cmds", "geometry_msgs/msg/TwistStamped")


def wait_for(bus: Bus, sub: Any, count: int, into: list[Any], timeout_s: float = 60.0) -> None:
    """Take samples from ``sub`` into ``into`` until there are ``count`` (or fail)."""
    deadline = time.monotonic() + timeout_s
    while len(into) < count:
        left = deadline - time.monotonic()
        assert left > 0, f"{len(into)} of {count} samples in {timeout_s} s"
        bus.wait([sub], min(left, 1.0))
        into.extend(m for m, _ in sub.take())


def speed(twist: Any) -> float:
    lin, ang = twist.twist.linear, twist.twist.angular
    return float(np.linalg.norm([lin.x, lin.y, lin.z, ang.x, ang.y, ang.z]))


@pytest.mark.slow
def test_killing_the_cell_ends_the_run_by_the_watchdog_with_a_stop(tmp_path: Path) -> None:
    dom = domain()
    sim = robot_sim(tmp_path, dom)
    live = planner(tmp_path, dom, "env.frame_timeout=1.0")
    with Bus(dom, loopback=True) as bus, running(sim, live):
        graph = bus.subscribe("/goc/graph", "std_msgs/msg/String", qos="reliable")
        sub, seen = twists_of(bus, "left"), []
        wait_for(bus, sub, 20, seen)  # the planner drives the cell
        sim.kill()
        code, err = finish(live)
        seen.extend(m for m, _ in sub.take())
        states = [json.loads(m.data) for m, _ in graph.take()]
    assert code == 0, err[-3000:]
    metrics = json.loads((tmp_path / "live" / "metrics.json").read_text())
    assert not metrics["success"] and "watchdog: no fresh observation within 1" in metrics["reason"]
    assert metrics["reason"].startswith("the watchdog stopped the arms")
    assert speed(seen[-1]) == 0.0  # the last command the arm got is a stop
    # the planner's state for a ROS user's tools: the graph's remaining nodes, every cycle
    nodes = {n["id"] for n in states[0]["nodes"]}
    assert states and all(set(g["remaining"]) <= nodes for g in states)
    assert len(states[0]["remaining"]) == len(nodes) and len(states[-1]["assignment"]) == 3


@pytest.mark.slow
def test_ctrl_c_stops_the_arms_before_the_planner_exits(tmp_path: Path) -> None:
    dom = domain()
    sim = robot_sim(tmp_path, dom)
    live = planner(tmp_path, dom)
    with Bus(dom, loopback=True) as bus, running(sim, live):
        sub, seen = twists_of(bus, "right"), []
        wait_for(bus, sub, 20, seen)
        live.send_signal(signal.SIGINT)
        finish(live)
        time.sleep(0.5)  # what was on the wire arrives (nothing is asserted about time)
        seen.extend(m for m, _ in sub.take())
        sim.send_signal(signal.SIGTERM)
        finish(sim)
    assert speed(seen[-1]) == 0.0  # the last command: a stop, sent before the planner exited


@pytest.mark.slow
def test_killing_the_planner_leaves_the_cell_holding_its_arms(tmp_path: Path) -> None:
    dom = domain()
    sim = robot_sim(tmp_path, dom, 0, "robot_sim.hold_timeout=0.3")
    live = planner(tmp_path, dom)
    with Bus(dom, loopback=True) as bus, running(sim, live):
        joints = bus.subscribe("/joint_states", "sensor_msgs/msg/JointState", qos="reliable")
        sub, seen = twists_of(bus, "left"), []
        wait_for(bus, sub, 20, seen)
        live.kill()
        finish(live)
        joints.take()  # forget what came before the planner died
        held: list[Any] = []
        wait_for(bus, joints, 30, held)  # 1.5 s of the cell's frames
        sim.send_signal(signal.SIGTERM)
        code, err = finish(sim)
    assert code == 0, err[-3000:]
    late = [np.asarray(m.position, float) for m in held[-15:]]  # well after hold_timeout
    assert all(np.array_equal(p, late[0]) for p in late)
    verdict = json.loads((tmp_path / "sim" / "verdict.json").read_text())
    assert verdict["holds_by_agent"]["left"] >= 1 and verdict["ended"] == "signal"

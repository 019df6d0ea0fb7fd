"""``goc robot-sim``: a world served as a simulated ROS 2 cell over DDS.

The world (``env=kinematic``, ``env=maniskill``, ...) is reset once; then, every control
period, robot-sim publishes its observation as a ROS 2 cell would
(:mod:`goc_ros2.cell_publisher`) and moves the arms by the commands it received
(:mod:`goc_ros2.command_inbox`), in real time or on sim time (:mod:`goc_ros2.sim_loop`);
the ``robot_sim`` node is :class:`goc_ros2.sim_settings.Settings`.

:func:`robot_sim_job` is the Hydra job: it checks the config, builds the world, serves one
episode until ``max_time``, the world's end or SIGTERM/SIGINT (:func:`stop_on_signals`),
then writes the world's verdict (``evaluate()`` after ``settle()``) with the loop's counts
to ``record_verdict`` as JSON (:meth:`goc_ros2.sim_loop.SimResult.verdict`).
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any, cast

from omegaconf import DictConfig, OmegaConf

from goc_framework import registry
from goc_framework.errors import ConfigError
from goc_framework.interfaces.world import World
from goc_ros2.dds import Bus
from goc_ros2.sim_loop import RobotSim
from goc_ros2.sim_settings import Settings

log = logging.getLogger("goc.robot_sim")

NOT_SERVED = ("ros2",)
"""Worlds robot-sim cannot serve (``env=ros2`` is the other side of the wire)."""


@contextlib.contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """An event SIGTERM and SIGINT set (in the main thread; elsewhere only the event).

    The handlers only set the event (no logging inside a signal handler); the previous
    handlers come back on exit.
    """
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum: int, frame: Any) -> None:
        stop.set()

    previous = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield stop
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def make_world(cfg: DictConfig) -> World:
    """The world ``cfg.env`` names; ``cameras: null`` (the default) renders.

    Raises:
        ConfigError: ``env=ros2`` or a bad world parameter (naming ``env.KEY``).
        PluginError: An unknown world.
    """
    node = OmegaConf.to_container(cfg.env, resolve=True)
    assert isinstance(node, dict)
    data = cast("dict[str, Any]", node)  # a config node's keys are strings
    name = str(data.pop("name", ""))
    if name in NOT_SERVED:
        raise ConfigError(
            f"env={name} is the planner's side of the wire; goc robot-sim serves a world "
            "(env=kinematic, env=maniskill, ...)"
        )
    if "cameras" in data and data["cameras"] is None:
        data["cameras"] = True  # a cell has cameras
    world = registry.create("env", name, config_key="env", **data)
    assert isinstance(world, World)
    return world


def _check_no_disturbance(cfg: DictConfig) -> None:
    kind = str(cfg.get("disturbance", {}).get("kind", "none"))
    if kind != "none":
        raise ConfigError(
            f"disturbance={kind}: goc robot-sim applies no disturbances (disturbance=none)"
        )


def robot_sim_job(cfg: DictConfig) -> dict[str, Any]:
    """The Hydra task function of ``goc robot-sim``: serve one episode, write its verdict.

    Returns:
        The verdict (also written to ``robot_sim.record_verdict``).

    Raises:
        ConfigError: A bad ``robot_sim`` key, top-level key, world or disturbance.
    """
    from hydra.core.hydra_config import HydraConfig

    from goc_framework.experiments.metrics import write_json
    from goc_framework.experiments.run import check_settings, configured_task

    hydra_cfg = HydraConfig.get()
    check_settings(cfg, hydra_cfg)
    node = OmegaConf.to_container(cfg.robot_sim, resolve=True) if "robot_sim" in cfg else {}
    assert isinstance(node, dict)
    settings = Settings.from_config(cast("dict[str, Any]", node))  # a node's keys: strings
    settings.topic_set()
    _check_no_disturbance(cfg)
    out_dir = Path(hydra_cfg.runtime.output_dir)
    path = Path(settings.record_verdict) if settings.record_verdict else out_dir / "verdict.json"
    task = configured_task(cfg)
    world = make_world(cfg)
    try:
        bus = Bus(domain_id=settings.domain_id, loopback=settings.loopback)
        try:
            with stop_on_signals() as stop:
                sim = RobotSim(world, bus, settings, [a.name for a in task.agents], stop)
                result = sim.run(task, int(cfg.seed))
            world.settle()
            verdict = result.verdict(world, sim.sim_time)
        finally:
            bus.close()
    finally:
        world.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, verdict)
    log.info(
        "robot-sim ended (%s) at t=%.3f s: success=%s, %d steps, %d late, %d holds -> %s",
        result.ended,
        result.t,
        verdict["success"],
        result.steps,
        result.late_steps,
        verdict["holds"],
        path,
    )
    return verdict

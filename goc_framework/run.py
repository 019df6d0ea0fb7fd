"""Build an episode from a Hydra configuration, run it, and write its outputs."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from goc_framework import registry
from goc_framework.episode import Disturbance, EpisodeResult, run_episode
from goc_framework.errors import ConfigError
from goc_framework.metrics import write_outputs
from goc_framework.recording import SLOTS, ProblemRecorder
from goc_framework.task_file import load_task

log = logging.getLogger("goc.run")


def _params(node: Any) -> tuple[str, dict[str, Any]]:
    """``(name, params)`` of a plugin config node ``{name: ..., **params}``."""
    data = (
        OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else dict(node)
    )
    assert isinstance(data, dict)
    if "name" not in data:
        raise ConfigError(f"plugin config {data} has no `name`")
    name = data.pop("name")
    return str(name), data


def build(cfg: DictConfig) -> dict[str, Any]:
    """Instantiate the task, world, perception source and planner a config names."""
    task = load_task(str(cfg.task))
    recorder = ProblemRecorder() if cfg.get("record_problems", False) else None
    solvers = {}
    for slot in SLOTS:
        name, params = _params(cfg.solver[slot])
        solver = registry.create(slot, name, **params)
        solvers[f"{slot}_solver"] = recorder.wrap(slot, solver) if recorder else solver
    env_name, env_params = _params(cfg.env)
    perc_name, perc_params = _params(cfg.perception)
    plan_name, plan_params = _params(cfg.planner)
    dist = OmegaConf.to_container(cfg.disturbance, resolve=True)
    assert isinstance(dist, dict)
    try:
        disturbance = Disturbance(**dist)  # type: ignore[arg-type]
    except TypeError as exc:
        raise ConfigError(
            f"disturbance: {exc}; valid keys: kind, at_time, after_node, delay, params"
        ) from None
    return {
        "task": task,
        "world": registry.create("env", env_name, **env_params),
        "perception": registry.create("perception", perc_name, **perc_params),
        "planner": registry.create("planner", plan_name, **solvers, **plan_params),
        "disturbances": [disturbance],
        "recorder": recorder,
    }


def run_from_config(cfg: DictConfig, out_dir: Path | None = None) -> EpisodeResult:
    """Run one episode as configured and write ``metrics.json``/``cycles.csv`` to ``out_dir``.

    ``out_dir`` defaults to Hydra's run directory.
    """
    parts = build(cfg)
    if out_dir is None:
        from hydra.core.hydra_config import HydraConfig

        out_dir = Path(HydraConfig.get().runtime.output_dir)
    world = parts["world"]
    try:
        result = run_episode(
            world,
            parts["perception"],
            parts["planner"],
            parts["task"],
            int(cfg.seed),
            float(cfg.max_time),
            parts["disturbances"],
        )
    finally:
        world.close()
    result.metrics["config"] = {
        "planner": str(cfg.planner.name),
        "env": str(cfg.env.name),
        "disturbance": str(cfg.disturbance.kind),
        "solvers": {slot: str(cfg.solver[slot].name) for slot in SLOTS},
    }
    write_outputs(out_dir, result.metrics, result.records, result.events)
    if parts["recorder"] is not None:
        parts["recorder"].save(out_dir / "problems.pkl.gz", meta={"task": parts["task"].name})
    m = result.metrics
    log.info(
        "%s seed=%s: success=%s cycles=%d avg_cycle=%.1f ms max_cycle=%.1f ms backtracks=%d -> %s",
        m["task"],
        m["seed"],
        m["success"],
        m["cycles"],
        1e3 * m["avg_cycle_s"],
        1e3 * m["max_cycle_s"],
        m["backtracks"],
        out_dir,
    )
    return result

"""Build an episode from a Hydra configuration, run it, and write its outputs."""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from goc_framework import registry
from goc_framework.errors import ConfigError, GocError, choices
from goc_framework.experiments import jobs, progress
from goc_framework.experiments.episode import Disturbance, EpisodeResult, run_episode
from goc_framework.experiments.graph_figure import graph_record
from goc_framework.experiments.metrics import write_json, write_outputs
from goc_framework.experiments.progress import episode_bar
from goc_framework.experiments.recording import SLOTS, ProblemRecorder
from goc_framework.interfaces.world import Observation, World
from goc_framework.model.task_file import load_task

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
    """Instantiate the task, world, perception source and planner a config names.

    A world option ``cameras: null`` (the default of the camera worlds) becomes whether the
    perception source reads camera frames (:attr:`Perception.needs_frames`), so
    ``perception=rgbd`` renders without ``env.cameras=true``.
    """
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
    episode_disturbances = disturbances(dist)  # checked before any plugin is built
    perception = registry.create("perception", perc_name, **perc_params)
    if "cameras" in env_params and env_params["cameras"] is None:
        env_params["cameras"] = bool(perception.needs_frames)  # null: as the source needs
    return {
        "task": task,
        "world": registry.create("env", env_name, **env_params),
        "perception": perception,
        "planner": registry.create("planner", plan_name, **solvers, **plan_params),
        "disturbances": episode_disturbances,
        "recorder": recorder,
    }


def disturbances(dist: dict[str, Any]) -> list[Disturbance]:
    """The episode's disturbances from the ``disturbance`` config.

    One disturbance (``kind``, ``at_time`` or ``after_node`` and ``delay``, ``params``), or
    ``kind: mix`` with ``items``: a list of such entries, each applied once.

    Raises:
        ConfigError: An unknown key, a ``mix`` without a list of ``items``, or a nested mix.
    """
    if dist.get("kind") != "mix":
        return [_disturbance(dist, "disturbance")]
    items = dist.get("items")
    extra = set(dist) - {"kind", "items"}
    if not isinstance(items, list) or not items or extra:
        raise ConfigError(
            "disturbance mix takes `items`: a non-empty list of disturbances "
            f"(got items={items!r}{', keys ' + choices(extra) if extra else ''}); "
            "valid keys: kind, items"
        )
    out = []
    for i, item in enumerate(items):
        where = f"disturbance.items[{i}]"
        if not isinstance(item, dict) or item.get("kind") == "mix":
            raise ConfigError(f"{where} must be one disturbance (a mapping, not a mix)")
        out.append(_disturbance(item, where))
    return out


def _disturbance(entry: dict[str, Any], where: str) -> Disturbance:
    try:
        return Disturbance(**entry)
    except TypeError as exc:
        raise ConfigError(
            f"{where}: {exc}; valid keys: kind, at_time, after_node, delay, params"
        ) from None


def run_from_config(
    cfg: DictConfig,
    out_dir: Path | None = None,
    progress: bool = False,
    on_observation: Callable[[World, Observation], None] | None = None,
) -> EpisodeResult:
    """Run one episode as configured and write its outputs to ``out_dir``.

    Writes ``graph.json``, ``cycles.csv``, ``events.json`` and, last, ``metrics.json``
    (with ``status: "ok"`` and the configuration's fingerprint ``config_sha256``).

    Args:
        cfg: The run's configuration.
        out_dir: Where to write; defaults to Hydra's run directory.
        progress: Show a progress bar of the episode's world time on stderr.
        on_observation: Called with the world and each of its observations (see
            :func:`~goc_framework.experiments.episode.run_episode`; ``goc record`` writes them).

    Returns:
        The episode's result.
    """
    parts = build(cfg)
    if out_dir is None:
        from hydra.core.hydra_config import HydraConfig

        out_dir = Path(HydraConfig.get().runtime.output_dir)
    world = parts["world"]
    if cfg.get("video", False):
        world.enable_video(out_dir)
    max_time = float(cfg.max_time)
    desc = f"{parts['task'].name} seed={cfg.seed}"
    try:
        with episode_bar(progress, desc, max_time) as on_step:
            result = run_episode(
                world,
                parts["perception"],
                parts["planner"],
                parts["task"],
                int(cfg.seed),
                max_time,
                parts["disturbances"],
                on_step=on_step,
                on_observation=on_observation,
            )
    finally:
        world.close()
    result.metrics["config"] = {
        "planner": str(cfg.planner.name),
        "env": str(cfg.env.name),
        "disturbance": str(cfg.disturbance.kind),
        "solvers": {slot: str(cfg.solver[slot].name) for slot in SLOTS},
    }
    result.metrics["status"] = "ok"
    result.metrics["config_sha256"] = jobs.fingerprint(cfg)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / "graph.json", graph_record(parts["task"], result.records))
    if parts["recorder"] is not None:
        parts["recorder"].save(out_dir / "problems.pkl.gz", meta={"task": parts["task"].name})
    write_outputs(out_dir, result.metrics, result.records, result.events)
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


def run_job(cfg: DictConfig) -> str:
    """The Hydra task function of ``goc run``: one run or one job of a sweep.

    Skips the job when ``skip_finished`` (default: true in a multirun, false in a single
    run) and its run directory already holds a finished job of the same configuration
    (see :func:`goc_framework.experiments.jobs.finished`). An exception inside the job is recorded
    in its ``metrics.json`` (status ``"error"``); in a multirun it is logged and the
    sweep goes on, in a single run it is raised again. In a multirun the job also drops
    its marker for the launching process (:func:`goc_framework.experiments.jobs.mark_job`).

    Args:
        cfg: The job's configuration.

    Returns:
        The job's status: ``"ok"``, ``"skipped"``, ``"error"`` or ``"config_error"``.

    Raises:
        Exception: Whatever the run raised, in a single (not multirun) run.
    """
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    hydra_cfg = HydraConfig.get()
    out_dir = Path(hydra_cfg.runtime.output_dir)
    multirun = hydra_cfg.mode == RunMode.MULTIRUN
    config_sha256 = jobs.fingerprint(cfg)
    status, error = "ok", ""
    if _skip(cfg, multirun, out_dir, config_sha256):
        status = "skipped"
    else:
        try:
            run_from_config(cfg, out_dir, progress=wanted(cfg.get("progress"), multirun))
        except Exception as exc:
            jobs.record_failure(out_dir, cfg, exc, config_sha256)
            if not multirun:
                raise
            status = "config_error" if isinstance(exc, GocError) else "error"
            error = f"{type(exc).__name__}: {exc}"
            log.error("job failed (%s), recorded in %s", error, out_dir / "metrics.json")
    if multirun:
        jobs.mark_job(Path(hydra_cfg.sweep.dir), int(hydra_cfg.job.num), out_dir, status, error)
    return status


def _skip(cfg: DictConfig, multirun: bool, out_dir: Path, config_sha256: str) -> bool:
    """Whether to skip the job (and log why it runs again when it had run before)."""
    setting = cfg.get("skip_finished")
    if not (multirun if setting is None else bool(setting)):
        return False
    done, why = jobs.finished(out_dir, config_sha256)
    if done:
        log.info("skipped %s: already finished (skip_finished=false runs it again)", out_dir)
    elif (out_dir / "metrics.json").exists():
        log.info("running %s again: %s", out_dir, why)
    return done


def wanted(setting: bool | None, multirun: bool) -> bool:
    """Whether an episode shows its bar: never in a sweep (that has its own), else as set."""
    return not multirun and progress.wanted(setting)

"""Build an episode from a Hydra configuration, run it, and write its outputs."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from omegaconf import DictConfig, OmegaConf

from goc_framework import registry
from goc_framework.errors import ConfigError, GocError, choices
from goc_framework.experiments import jobs, progress
from goc_framework.experiments.episode import Disturbance, EpisodeResult, run_episode
from goc_framework.experiments.graph_figure import graph_record
from goc_framework.experiments.metrics import write_json, write_outputs
from goc_framework.experiments.progress import episode_bar
from goc_framework.interfaces.options import ParameterError, flag_param, integer_param, real_param
from goc_framework.interfaces.viz import Visualizer
from goc_framework.interfaces.world import Observation, World
from goc_framework.model.graph import TaskGraph
from goc_framework.model.task_file import load_task

if TYPE_CHECKING:
    from goc_framework.experiments.viz import SolveTap

# Imported where used: recording and viz import the planning problems (scipy.sparse, some
# 0.13 s), which a run that stops on bad input never needs.

log = logging.getLogger("goc.run")


def _params(node: Any) -> tuple[str, dict[str, Any]]:
    """``(name, params)`` of a plugin config node ``{name: ..., **params}``."""
    data = (
        OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else dict(node)
    )
    assert isinstance(data, dict)
    params = cast("dict[str, Any]", data)  # a config node's keys are strings
    if "name" not in params:
        raise ConfigError(f"plugin config {params} has no `name`")
    name = params.pop("name")
    return str(name), params


def build(cfg: DictConfig, tap: SolveTap | None = None) -> dict[str, Any]:
    """Instantiate the task, world, perception source and planner a config names.

    With a ``tap`` (a visualiser's, :mod:`goc_framework.experiments.viz`) every solver is
    wrapped so that the tap sees its calls.

    A world option ``cameras: null`` (the default of the camera worlds) becomes whether the
    perception source reads camera frames (:attr:`Perception.needs_frames`), so
    ``perception=rgbd`` renders without ``env.cameras=true``.

    The disturbances are checked before any plugin is built (:func:`disturbances`), and
    their kinds and parameters against the world's once it is built, before the episode
    (:func:`check_world_disturbances`).

    Raises:
        ConfigError: A top-level key out of its range (:func:`check_settings`), a bad
            disturbance (one the world does not know), or a plugin parameter a plugin
            cannot use (naming its key).
    """
    from goc_framework.experiments.recording import SLOTS, ProblemRecorder

    check_settings(cfg)
    task = configured_task(cfg)
    recorder = ProblemRecorder() if cfg.get("record_problems", False) else None
    solvers = {}
    for slot in SLOTS:
        name, params = _params(cfg.solver[slot])
        solver = registry.create(slot, name, config_key=f"solver.{slot}", **params)
        solver = recorder.wrap(slot, solver) if recorder else solver
        solvers[f"{slot}_solver"] = tap.wrap(slot, solver) if tap else solver
    env_name, env_params = _params(cfg.env)
    perc_name, perc_params = _params(cfg.perception)
    plan_name, plan_params = _params(cfg.planner)
    dist_node = OmegaConf.to_container(cfg.disturbance, resolve=True)
    assert isinstance(dist_node, dict)
    dist = cast("dict[str, Any]", dist_node)  # a config node's keys are strings
    episode_disturbances = disturbances(dist, task)  # checked before any plugin is built
    perception = registry.create("perception", perc_name, config_key="perception", **perc_params)
    if "cameras" in env_params and env_params["cameras"] is None:
        env_params["cameras"] = bool(perception.needs_frames)  # null: as the source needs
    world = registry.create("env", env_name, config_key="env", **env_params)
    try:
        check_world_disturbances(world, episode_disturbances, disturbance_keys(dist))
        planner = registry.create(
            "planner", plan_name, config_key="planner", **solvers, **plan_params
        )
    except BaseException:
        world.close()
        raise
    return {
        "task": task,
        "world": world,
        "perception": perception,
        "planner": planner,
        "disturbances": episode_disturbances,
        "recorder": recorder,
    }


TOP_LEVEL_KEYS = (
    "task",
    "seed",
    "max_time",
    "record_problems",
    "video",
    "skip_finished",
    "progress",
    "env",
    "planner",
    "solver",
    "perception",
    "disturbance",
    "viz",
)
"""The top-level keys of ``goc run``'s configuration (``goc_framework/conf/config.yaml``);
config-group options may add their own (``replay`` with ``env=replay``)."""


def check_settings(cfg: DictConfig, hydra: Any | None = None) -> None:
    """Check the top-level keys of a run's config (those it has).

    ``seed`` is an integer >= 0 (``1.0`` is 1, ``1.5`` is refused), ``max_time`` a finite
    number > 0 and, with the world's ``env.control_dt``, at most :data:`MAX_STEPS` steps
    (``max_time / env.control_dt``), ``task`` a string (a task name or file),
    ``record_problems`` and ``video`` booleans, ``skip_finished`` and ``progress`` null or
    booleans. Given Hydra's config of the job, a top-level key that only the command line
    added (``+max_tme=3``: a typo that nothing would read) is refused too
    (:func:`added_top_level_keys`).

    Args:
        cfg: The run's configuration.
        hydra: Hydra's config of the job (``HydraConfig.get()``: its
            ``overrides.task`` and ``runtime.choices``); ``None``: added keys are not
            checked (a config built in code).

    Raises:
        ConfigError: Naming the key, what it must be and the value it has (an added key:
            the valid top-level keys).
    """
    if hydra is not None:
        added = added_top_level_keys(cfg, hydra.overrides.task, hydra.runtime.choices)
        if added:
            valid = [k for k in cfg if k not in added]
            listed = ", ".join(repr(k) for k in added)
            raise ConfigError(
                f"unknown top-level key(s) {listed} (added with `+` on the command line; "
                f"nothing reads them); valid: {choices(str(k) for k in valid)}"
            )
    if "seed" in cfg:
        integer_param("seed", cfg.seed, low=0)
    if "max_time" in cfg:
        real_param("max_time", cfg.max_time, low=0.0, strict=True)
        _check_steps(cfg)
    if "task" in cfg and not isinstance(cfg.task, str):
        raise ParameterError("task", f" must be a task name or a task YAML file, got {cfg.task!r}")
    for key in ("record_problems", "video"):
        if key in cfg:
            flag_param(key, cfg[key])
    for key in ("skip_finished", "progress"):
        if cfg.get(key) is not None:
            flag_param(key, cfg[key])


MAX_STEPS = 10**6
"""Most world steps an episode may take, ``max_time / env.control_dt`` (a minute at 60 us a
step): more is an episode that would run for days (``env.control_dt=1e-308``: forever)."""


def _check_steps(cfg: DictConfig) -> None:
    """Refuse ``max_time / env.control_dt`` above :data:`MAX_STEPS` (where both are numbers).

    A ``control_dt`` that is not a number > 0 is left to the world to refuse (its own
    message names its range).
    """
    env = cfg.get("env")
    if not isinstance(env, DictConfig) or "control_dt" not in env:
        return
    try:
        dt = real_param("env.control_dt", env.control_dt, low=0.0, strict=True)
    except ParameterError:
        return
    steps = float(cfg.max_time) / dt
    if steps > MAX_STEPS:
        raise ConfigError(
            f"max_time / env.control_dt (the steps an episode may take) must be <= "
            f"{MAX_STEPS}, got {cfg.max_time!r} / {env.control_dt!r} = {steps:.3g}: "
            "lower max_time or raise env.control_dt"
        )


def added_top_level_keys(
    cfg: DictConfig, overrides: Iterable[str], groups: Iterable[str] = ()
) -> list[str]:
    """The top-level keys of ``cfg`` that only added overrides (``+key=...``) put there.

    A key is added by the command line when every value under it was set by an override
    that adds (``+max_tme=3``, ``+foo.bar=1``, ``++foo=1``) and it is neither one of
    :data:`TOP_LEVEL_KEYS` nor a config group (``+experiment=table1``). A key a config
    file sets (``replay``) is not, even where an override adds to it
    (``+replay.perception_params.min_pixels=10``).

    Args:
        cfg: The job's configuration.
        overrides: The command line's overrides (Hydra's ``hydra.overrides.task``).
        groups: The config groups of the composition (Hydra's ``hydra.runtime.choices``).

    Returns:
        The added keys, sorted.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    try:
        parsed = OverridesParser.create().parse_overrides([str(o) for o in overrides])
    except HydraException:  # composition refused it already (goc run); nothing to check
        return []
    skip = {str(g) for g in groups}
    added: dict[str, list[str]] = {}
    for o in parsed:
        if (o.is_add() or o.is_force_add()) and o.key_or_group not in skip:
            added.setdefault(o.key_or_group.split(".", 1)[0], []).append(o.key_or_group)
    candidates = [k for k in added if k not in TOP_LEVEL_KEYS and k in cfg]
    if not candidates:
        return []
    data = OmegaConf.to_container(cfg, resolve=False)
    assert isinstance(data, dict)
    return sorted(
        k
        for k in candidates
        if all(
            any(path == a or path.startswith(f"{a}.") for a in added[k])
            for path in _leaf_keys(data[k], k)
        )
    )


def _leaf_keys(node: Any, key: str) -> Iterator[str]:
    """The dotted keys of the values under ``node`` (``key`` itself for a value or ``{}``)."""
    if isinstance(node, dict) and node:
        for name, child in node.items():
            yield from _leaf_keys(child, f"{key}.{name}")
    else:
        yield key


def disturbances(dist: dict[str, Any], task: TaskGraph | None = None) -> list[Disturbance]:
    """The episode's disturbances from the ``disturbance`` config.

    One disturbance (``kind``, ``at_time`` or ``after_node`` and ``delay``, ``params``), or
    ``kind: mix`` with ``items``: a list of such entries, each applied once.

    Args:
        dist: The ``disturbance`` config as a dictionary.
        task: The episode's task: an ``after_node`` must be one of its nodes, or ``grasp``
            when one of them closes a gripper (``None``: not checked).

    Returns:
        The disturbances, one per entry.

    Raises:
        ConfigError: An unknown key, a ``mix`` without a list of ``items``, a nested mix, or
            a bad value (``disturbance.delay``, ``disturbance.items[1].after_node``, ...).
    """
    if dist.get("kind") != "mix":
        return [_disturbance(dist, "disturbance", task)]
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
        out.append(_disturbance(item, where, task))
    return out


def disturbance_keys(dist: dict[str, Any]) -> list[str]:
    """The config key of each disturbance :func:`disturbances` returns for ``dist``.

    ``["disturbance"]``, or for a mix ``["disturbance.items[0]", "disturbance.items[1]", ...]``.
    """
    if dist.get("kind") != "mix":
        return ["disturbance"]
    return [f"disturbance.items[{i}]" for i in range(len(dist.get("items") or []))]


def check_world_disturbances(
    world: World, episode: Sequence[Disturbance], keys: Sequence[str]
) -> None:
    """Each disturbance is one the world knows, with parameters it takes.

    A world that can tell lists its disturbances in :attr:`~goc_framework.interfaces.world.
    World.disturbance_kinds`: kind -> the names of its parameters (the table its ``disturb``
    checks a request against with :func:`~goc_framework.interfaces.world.check_disturbance`).
    A world without one (``None``) is asked nothing here: its ``disturb`` refuses a kind it
    does not know when the disturbance fires.

    Args:
        world: The episode's world (built, not yet reset).
        episode: The episode's disturbances.
        keys: The config key of each (:func:`disturbance_keys`).

    Raises:
        ConfigError: An unknown kind (naming ``disturbance.kind`` and the world's kinds) or
            parameter (naming ``disturbance.params`` and the kind's parameters).
    """
    known = world.disturbance_kinds
    if known is None:
        return
    env = f"env {world.name!r}" if world.name else "the world"
    for dist, key in zip(episode, keys, strict=True):
        if dist.kind == "none":
            continue
        if dist.kind not in known:
            valid = [*known, "none", *(["mix"] if key == "disturbance" else [])]
            raise ConfigError(
                f"{key}.kind={dist.kind!r}: {env} has no such disturbance; valid: {choices(valid)}"
            )
        unknown = set(dist.params) - set(known[dist.kind])
        if unknown:
            raise ConfigError(
                f"{key}.params: disturbance {dist.kind!r} of {env} has no parameter(s) "
                f"{choices(unknown)}; valid: {choices(known[dist.kind])}"
            )


def _disturbance(entry: dict[str, Any], where: str, task: TaskGraph | None) -> Disturbance:
    """One disturbance from its config entry at ``where`` (``disturbance.items[1]``)."""
    try:
        dist = Disturbance(**entry)
    except TypeError as exc:
        raise ConfigError(
            f"{where}: {exc}; valid keys: kind, at_time, after_node, delay, params"
        ) from None
    except ParameterError as exc:
        raise exc.under(where) from None
    if task is not None and dist.after_node is not None:
        _check_after_node(dist.after_node, task, f"{where}.after_node")
    return dist


def _check_after_node(node: str, task: TaskGraph, key: str) -> None:
    """``node`` names a node of ``task``, or is ``grasp`` and some node closes a gripper."""
    grasps = [v for v, n in task.nodes.items() if n.gripper == "close"]
    valid = ["grasp", *task.nodes] if grasps else list(task.nodes)
    if node not in valid:
        why = "no node of it closes a gripper" if node == "grasp" else "it has no such node"
        raise ConfigError(
            f"{key}={node!r} never fires in task {task.name!r} ({why}); valid: {choices(valid)}"
        )


def run_from_config(
    cfg: DictConfig,
    out_dir: Path | None = None,
    progress: bool | str = False,
    on_observation: Callable[[World, Observation], None] | None = None,
) -> EpisodeResult:
    """Run one episode as configured and write its outputs to ``out_dir``.

    Writes ``graph.json``, ``cycles.csv``, ``events.json`` and, last, ``metrics.json``
    (with ``status: "ok"`` and the configuration's fingerprint ``config_sha256``); with
    ``viz=NAME`` also the visualiser's file (``run.rrd``), closed before ``metrics.json``.

    Args:
        cfg: The run's configuration.
        out_dir: Where to write; defaults to Hydra's run directory.
        progress: Show a progress bar of the episode's world time on stderr;
            ``"lines"`` (:data:`~goc_framework.experiments.progress.LINES`): a log line
            every 10 s instead (:func:`~goc_framework.experiments.progress.episode_mode`).
        on_observation: Called with the world and each of its observations (see
            :func:`~goc_framework.experiments.episode.run_episode`; ``goc record`` writes them).

    Returns:
        The episode's result.
    """
    if out_dir is None:
        from hydra.core.hydra_config import HydraConfig

        out_dir = Path(HydraConfig.get().runtime.output_dir)
    from goc_framework.experiments.recording import SLOTS
    from goc_framework.experiments.viz import SolveTap

    check_settings(cfg)
    viz = visualizer(cfg, out_dir)
    tap = SolveTap() if viz is not None else None
    try:
        parts = build(cfg, tap)
    except BaseException:
        if viz is not None:
            viz.close()
        raise
    world = parts["world"]
    max_time = float(cfg.max_time)
    desc = f"{parts['task'].name} seed={cfg.seed}"
    try:
        if cfg.get("video", False):
            world.enable_video(out_dir)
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
                viz=viz,
                solves=tap.drain if tap is not None else None,
            )
    finally:
        world.close()
        if viz is not None:
            viz.close()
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
        parts["recorder"].save(out_dir / "problems.npz", meta={"task": parts["task"].name})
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


def visualizer(cfg: DictConfig, out_dir: Path) -> Visualizer | None:
    """The visualiser the ``viz`` node names, writing into ``out_dir`` (``None``: ``viz=none``).

    A config without a ``viz`` node (one built in code) has none.

    Raises:
        PluginError: An unknown visualiser (listing the valid ones).
        ConfigError: A parameter it does not take or cannot use (``viz.KEY``).
    """
    from goc_framework.experiments.viz import build_visualizer

    node = cfg.get("viz")
    if node is None:
        return None
    params: dict[str, Any]
    if isinstance(node, str):  # viz=NAME given where the config has no viz group
        name, params = node, {}
    else:
        name, params = _params(node)
    if name != "none":
        out_dir.mkdir(parents=True, exist_ok=True)
    return build_visualizer(name, params, out_dir)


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
    try:
        check_settings(cfg, hydra_cfg)  # skip_finished and progress are read before build
        if _skip(cfg, multirun, out_dir, config_sha256):
            status = "skipped"
        else:
            shown = progress.episode_mode(cfg.get("progress"), multirun)
            run_from_config(cfg, out_dir, progress=shown)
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
    """Whether an episode shows its bar: never in a sweep (that has its own), else as set.

    (``goc run`` passes :func:`~goc_framework.experiments.progress.episode_mode` instead,
    which adds periodic lines where stderr is not a terminal.)
    """
    return not multirun and progress.wanted(setting)


def configured_task(cfg: DictConfig) -> TaskGraph:
    """The task ``cfg.task`` names (a task's name or a task file's path).

    A relative path is the launch directory's: with ``hydra.job.chdir=true`` a job runs in
    its output directory, where the file the user named is not.

    Raises:
        TaskFileError: No such task (see :func:`~goc_framework.model.task_file.load_task`).
    """
    from hydra.core.hydra_config import HydraConfig

    spec = str(cfg.task)
    if HydraConfig.initialized() and not Path(spec).is_absolute() and not Path(spec).exists():
        launched = Path(str(HydraConfig.get().runtime.cwd)) / spec
        if launched.exists():
            spec = str(launched)
    return load_task(spec)

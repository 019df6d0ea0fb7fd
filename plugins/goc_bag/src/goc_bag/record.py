"""``goc record [overrides]``: run an episode like ``goc run`` and write it as a ROS 2 bag.

The configuration is ``goc run``'s plus the ``record`` node (``conf/goc_record.yaml``):
``record.path`` (default ``<run dir>/run``: a rosbag2 directory, ``metadata.yaml`` and
``run.mcap``; a path ending in ``.mcap`` is a bare MCAP file), ``record.depth_encoding``,
``record.compression``, ``record.color_format`` (``raw`` or ``jpeg``), ``record.topics``,
``record.profile`` (``goc`` or ``realsense``, see :mod:`goc_bag.realsense`) and
``record.realsense`` (that profile's artefacts). The recording appears at ``record.path``
only once it is whole (:class:`~goc_bag.writer.Staging`). The run directory gets the usual
outputs and ``record.json``: the recording's path, layout (``rosbag2`` or ``mcap``) and
total size [B], steps, frames, bytes per frame and the time spent writing per step [s]; a
``realsense`` recording also the ``goc run`` overrides that replay it
(:func:`replay_overrides`). The command itself is
:func:`goc_bag.command.record_command`, registered under the ``goc_framework.commands``
entry-point group.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from goc_bag.realsense import RealsenseNoise
from goc_bag.topics import Topics
from goc_bag.writer import BagRecorder
from goc_framework.experiments import progress
from goc_framework.experiments.metrics import write_json
from goc_framework.experiments.run import configured_task, run_from_config

log = logging.getLogger("goc.record")

DEFAULT_NAME = "run"
"""``record.path`` under the run directory when none is given (a rosbag2 directory)."""


def recorder(cfg: DictConfig, out_dir: Path) -> BagRecorder:
    """The bag writer the ``record`` node of ``cfg`` configures."""
    rec = cfg.record
    path = Path(str(rec.path)) if rec.get("path") else out_dir / DEFAULT_NAME
    task = configured_task(cfg)
    meta: dict[str, Any] = {
        "task": task.name,
        "seed": int(cfg.seed),
        "env": str(cfg.env.name),
        "perception": str(cfg.perception.name),
        "planner": str(cfg.planner.name),
    }
    topics = OmegaConf.to_container(rec.topics, resolve=True) if rec.get("topics") else {}
    assert isinstance(topics, dict)
    noise = OmegaConf.to_container(rec.realsense, resolve=True) if rec.get("realsense") else {}
    assert isinstance(noise, dict)
    return BagRecorder(
        path,
        [a.name for a in task.agents],
        meta,
        Topics.from_config(topics),  # type: ignore[arg-type]
        depth_encoding=str(rec.get("depth_encoding", "auto")),
        compression=str(rec.get("compression", "zstd")),
        profile=str(rec.get("profile", "goc")),
        noise=RealsenseNoise.from_config(noise),  # type: ignore[arg-type]
        seed=int(cfg.seed),
        color_format=str(rec.get("color_format", "raw")),
    )


def record(cfg: DictConfig, out_dir: Path, progress: bool | str = False) -> dict[str, Any]:
    """Run the configured episode, write its bag and ``out_dir/record.json``.

    Returns:
        The bag's statistics (see :meth:`~goc_bag.writer.BagRecorder.close`).
    """
    from hydra.core.hydra_config import HydraConfig

    from goc_framework.experiments.run import check_settings

    check_settings(cfg, HydraConfig.get() if HydraConfig.initialized() else None)
    bag = recorder(cfg, out_dir)
    try:
        result = run_from_config(cfg, out_dir, progress=progress, on_observation=bag.observe)
    except BaseException:
        bag.abort()
        raise
    stats = bag.close(result.records)
    if bag.real:
        stats["replay_overrides"] = replay_overrides(bag.meta, str(stats["path"]))
        log.info(
            "a realsense bag carries no scene metadata; replay it with: goc run %s",
            " ".join(stats["replay_overrides"]),
        )
    write_json(out_dir / "record.json", stats)
    log.info(
        "recording %s (%s): %.2f MB, %d steps, %d frames, %.1f kB/frame, writing %.1f ms/step",
        stats["path"],
        "rosbag2 directory" if stats["layout"] == "rosbag2" else "MCAP file",
        stats["bytes"] / 1e6,
        stats["steps"],
        stats["frames"],
        (stats["bytes_per_frame"] or 0.0) / 1e3,
        1e3 * stats["write_s_per_step"],
    )
    return stats


def replay_overrides(meta: dict[str, Any], path: str) -> list[str]:
    """What ``goc run`` needs to replay a bag without scene metadata as it was recorded.

    The one place that builds ``record.json``'s ``replay_overrides`` (and the command the
    log shows): the task, the recorded world's planner margins (a real robot's bag needs
    the same, given by hand) and whether its tool frames carry the tools' orientations,
    with ``perception=replay`` and the ``color`` segmenter (the bag has no segmentation);
    then, for arms recorded as joint states (``meta["arms"]``, from
    :meth:`~goc_bag.writer.RobotArms.describe`), how to read them back (marked below).

    Args:
        meta: The recorder's metadata (:attr:`~goc_bag.writer.BagRecorder.meta`).
        path: The recording (a rosbag2 directory or an ``.mcap`` file).

    Returns:
        Overrides, each one shell word (quoted where it holds spaces or braces).
    """
    margins = ", ".join(f"{k}: {v:g}" for k, v in sorted(meta.get("margins", {}).items()))
    out = [
        "perception=replay",
        f"replay.path={path}",
        f"replay.task={meta['task']}",
        "replay.perception=rgbd",
        "'replay.perception_params={segmenter: color}'",
        f"'replay.margins={{{margins}}}'",
        f"replay.tool_rotations={str(bool(meta.get('tool_rotations'))).lower()}",
    ]
    # --- arms recorded as joint states (RobotArms): the replay keys are the lead's to define
    # (replay.profile=..., the arm mapping). Proposed here: one ArmSpec.from_config mapping
    # per agent under replay.arms ({urdf, prefix, tool_link}; urdf: panda for ManiSkill's).
    arms = meta.get("arms") or {}
    if arms:
        specs = ", ".join(f"{agent}: {{{arm_keys(arm)}}}" for agent, arm in sorted(arms.items()))
        out.append(f"'replay.arms={{{specs}}}'")
    return out


def arm_keys(arm: dict[str, str]) -> str:
    """``urdf: ..., prefix: ..., tool_link: ...`` of one arm (Hydra's dict syntax).

    The Panda URDF ManiSkill ships is ``panda`` (:func:`goc_bag.arms.panda_urdf`), any other
    its quoted path.
    """
    from goc_bag.arms import PANDA, panda_urdf
    from goc_framework.errors import ConfigError

    urdf = arm["urdf"]
    try:
        word = PANDA if Path(urdf).resolve() == panda_urdf().resolve() else json.dumps(urdf)
    except ConfigError:  # no ManiSkill here: the path it was recorded from
        word = json.dumps(urdf)
    return f"urdf: {word}, prefix: {arm['prefix']}, tool_link: {arm['tool_link']}"


def record_job(cfg: DictConfig) -> str:
    """The Hydra task function of ``goc record`` (one run)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    hydra_cfg = HydraConfig.get()
    multirun = hydra_cfg.mode == RunMode.MULTIRUN
    shown = progress.episode_mode(cfg.get("progress"), multirun)
    record(cfg, Path(hydra_cfg.runtime.output_dir), shown)
    return "ok"

"""Bad input that Hydra lets through to a job or to a sweep's launch, caught as bad input.

Hydra composes a config without resolving it, and a multirun composes each job's config only
once the sweep has started. So two kinds of bad input would otherwise reach Hydra's own
error handling (exit 1, a traceback or Hydra's bare message):

- a value that does not resolve: an interpolation to a missing key (``seed='${nope}'``),
  an unset environment variable (``${oc.env:NOPE}``), a mandatory value left ``???``.
  :func:`resolution_error` finds it before the job runs (:func:`check_job` records it);
- a swept value that does not compose (``env=kinematic,nope``, ``planner.nope=1,2``):
  :func:`sweep_value_error` composes each swept value once before any job runs and names
  the first job that fails (a value that fails only with another is found by Hydra's
  basic sweeper when it composes that job's batch).

Messages of what does not compose name the culprit override where Hydra's do not
(:func:`composition_message`).
"""

from __future__ import annotations

import hashlib
import logging
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import MissingMandatoryValue, OmegaConfBaseException

from goc_framework.errors import ConfigError

log = logging.getLogger("goc.run")

_RAISED = re.compile(r"^\w+ raised while resolving interpolation: ")
"""OmegaConf's prefix naming the Python exception a resolver raised (left out of messages)."""
_KEY_PART = re.compile(r"\[(\d+)\]|([^.\[\]]+)")
"""One step of an OmegaConf key: ``[3]`` (a list index) or a name."""


def resolution_error(cfg: DictConfig) -> ConfigError | None:
    """The first value of ``cfg`` that does not resolve, as bad input naming its key.

    Args:
        cfg: A job's configuration (without Hydra's node).

    Returns:
        ``None`` when every value resolves, else a :class:`ConfigError` such as
        ``seed=${nope} does not resolve: Interpolation key 'nope' not found`` or
        ``planner.sync_gap is ??? (a mandatory value): give it one``.
    """
    try:
        OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)
    except OmegaConfBaseException as exc:
        key = str(getattr(exc, "full_key", "") or "") or "<config>"
        if isinstance(exc, MissingMandatoryValue):
            return ConfigError(f"{key} is ??? (a mandatory value): give it one ({key}=...)")
        reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        reason = _RAISED.sub("", reason)  # "KeyError raised while resolving ...: " -> the cause
        raw = _raw_value(cfg, key)
        shown = f"{key}={raw}" if raw is not None else key
        return ConfigError(f"{shown} does not resolve: {reason}")
    return None


def _raw_value(cfg: DictConfig, key: str) -> str | None:
    """The unresolved text of ``cfg``'s value at ``key`` (``a.b[1].c``), if it is a scalar."""
    node: Any = OmegaConf.to_container(cfg, resolve=False)
    for index, name in _KEY_PART.findall(key):
        try:
            node = node[int(index)] if index else node[name]
        except (KeyError, IndexError, TypeError):
            return None
    return node if isinstance(node, str) else None


def check_job(cfg: DictConfig) -> ConfigError | None:
    """Check that a job's configuration resolves; record it as bad input where it does not.

    The job's ``metrics.json`` is written as for any job that failed on bad input
    (:func:`goc_framework.experiments.jobs.record_failure`); in a multirun the job also
    drops its marker with status ``config_error``, so the sweep counts it as bad input and
    goes on with the next job.

    Args:
        cfg: The job's configuration, inside Hydra's job (``HydraConfig`` is set).

    Returns:
        ``None`` when it resolves, else the error (already recorded).
    """
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    from goc_framework.experiments import jobs

    problem = resolution_error(cfg)
    if problem is None:
        return None
    hydra_cfg = HydraConfig.get()
    out_dir = Path(hydra_cfg.runtime.output_dir)
    digest = hashlib.sha256(OmegaConf.to_yaml(cfg).encode()).hexdigest()  # unresolved
    jobs.record_failure(out_dir, cfg, problem, digest)
    if hydra_cfg.mode == RunMode.MULTIRUN:
        error = f"{type(problem).__name__}: {problem}"
        log.error("job failed (%s), recorded in %s", error, out_dir / "metrics.json")
        jobs.mark_job(
            Path(hydra_cfg.sweep.dir), int(hydra_cfg.job.num), out_dir, "config_error", error
        )
    return problem


MAX_PROBES = 500
"""The most jobs :func:`sweep_value_error` composes before a sweep runs (some 0.1 s each)."""


def sweep_value_error(composer: Any, master: Any, given: list[str]) -> str | None:
    """Compose each swept value once before a sweep runs; the first that fails, as bad input.

    Not every job is composed (that is the sweep's product of values, some 0.1 s each: a
    sweep of 100,000 seeds would start no job for hours): each swept value is composed once,
    with every other key at its first value (:func:`~goc_framework.experiments.sweep.
    probe_jobs`), and only for keys that may fail to compose (a group, a missing or typed
    key; not ``seed=range(100000)``: :func:`_may_fail`), at most :data:`MAX_PROBES` jobs.
    A combination of values that fails only together is found by Hydra's basic sweeper
    when it composes the batch of its job (then the jobs before it have run). The probes'
    directory names (``hydra.sweep.subdir``) are checked too.

    Returns:
        ``None``, ``sweep job N (OVERRIDES) cannot be composed (no job ran): HYDRA'S
        MESSAGE``, ``the sweep cannot be expanded (no job ran): OVERRIDE: MESSAGE``, or
        ``hydra.sweep.subdir=... cannot be used: ...``.
    """
    from hydra.errors import HydraException
    from omegaconf import open_dict
    from omegaconf.errors import OmegaConfBaseException

    from goc_framework.cli.run_dirs import raw_override, subdir_problem
    from goc_framework.experiments import sweep

    errors = (HydraException, OmegaConfBaseException)
    loader = composer.config_loader
    try:
        lists = sweep.swept_lists(master, loader)
    except errors as exc:
        culprit = ""
        for arg in sweep.sweep_arguments(master):  # the override that cannot be expanded alone
            try:
                sweep.sweep_jobs(master, loader, [arg])
            except errors:
                culprit = f"{arg}: "
                break
        return f"the sweep cannot be expanded (no job ran): {culprit}{hydra_message(exc)}"
    if lists is None:
        return None
    risky = _may_fail(master, loader)
    probes = [
        (num, job)
        for num, job in sweep.probe_jobs(lists)
        if num == 0 or any(o.split("=", 1)[0] in risky for o in job if o not in _firsts(lists))
    ]
    for num, job in probes[:MAX_PROBES]:
        try:
            job_config = loader.load_sweep_config(master, list(job))
        except errors as exc:
            shown = " ".join(job)
            return (
                f"sweep job {num} ({shown}) cannot be composed (no job ran): {hydra_message(exc)}"
            )
        with open_dict(job_config):
            job_config.hydra.job.num = num
            job_config.hydra.job.id = str(num)
        problem = subdir_problem(job_config)
        if problem is not None:
            shown = raw_override(master, "hydra.sweep.subdir", given)
            return f"{shown} cannot be used for sweep job {num} ({' '.join(job)}): {problem}"
    return None


def _firsts(lists: dict[str, list[str]]) -> set[str]:
    return {v[0] for v in lists.values()}


def _may_fail(master: Any, config_loader: Any) -> set[str]:
    """The swept keys whose values may fail to compose.

    A value of a key the master config has, untyped, composes whatever it is (whether it is
    good is the job's to check). Anything else may not: a config group
    (``env=kinematic,nope``), a missing key (``planner.nope=1,2``), ``+``/``++``/``~``, a
    typed node.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from omegaconf import DictConfig, OmegaConf
    from omegaconf.nodes import AnyNode

    from goc_framework.experiments.sweep import sweep_arguments

    choices = OmegaConf.select(master, "hydra.runtime.choices") or {}
    parser = OverridesParser.create(config_loader=config_loader)
    risky: set[str] = set()
    for o in parser.parse_overrides(sweep_arguments(master)):
        if not o.is_sweep_override():
            continue
        key = o.key_or_group
        name = o.get_key_element()
        if o.is_add() or o.is_delete() or o.is_force_add() or o.package is not None:
            risky.add(name)
            continue
        if "/" in key or key in choices:
            risky.add(name)
            continue
        parent, _, leaf = key.rpartition(".")
        container = OmegaConf.select(master, parent) if parent else master
        untyped = (
            isinstance(container, DictConfig)
            and leaf in container
            and isinstance(container._get_node(leaf), AnyNode)
        )
        if not untyped:
            risky.add(name)
    return risky


def hydra_message(exc: Exception) -> str:
    """A Hydra error as Hydra prints it: its text, then the first line of an OmegaConf cause.

    An option of a config group that Hydra cannot find (``env=nope``, ``viz=rerun``
    without goc-rerun) is one line instead (:func:`missing_option_message`).
    """
    missing = missing_option_message(exc)
    if missing is not None:
        return missing
    text = str(exc).strip()
    cause = exc.__cause__
    if isinstance(cause, OmegaConfBaseException) and str(cause).strip():
        text += "\n" + str(cause).strip().splitlines()[0]
    return text


def composition_message(
    exc: Exception, overrides: list[str], fails_alone: Callable[[str], str | None]
) -> str:
    """:func:`hydra_message` of a config that does not compose, naming the culprit override.

    Hydra names the key in most messages (``Could not override 'planner.nope'``), but not
    in a parse error of a value (``seed=[``: ``no viable alternative at input '['``) or in
    what its defaults list raises (``=5``). Then the message starts with the override:
    the one a parse error carries, else the first that fails the same way on its own.

    Args:
        exc: What composing raised.
        overrides: The command line's overrides.
        fails_alone: The message composing with only this override gives (``None``: none).

    Returns:
        The message.
    """
    from hydra.errors import OverrideParseException

    text = hydra_message(exc)
    if isinstance(exc, OverrideParseException) and exc.override:
        return text if exc.override in text else f"override {exc.override!r}: {text}"
    keys = [re.split(r"[=@]", o.lstrip("+~"), maxsplit=1)[0] for o in overrides]
    if any(key and key in text for key in keys):
        return text
    for override in overrides:
        if fails_alone(override) == text:
            return f"override {override!r}: {text}"
    return text


_IN_PARENT = re.compile(r"^In '([^']+)': ")
"""Hydra's prefix naming the config whose defaults list names the missing option."""


def missing_option_message(exc: Exception) -> str | None:
    """One line for a config-group option Hydra cannot find, instead of Hydra's dump.

    Hydra's message spans lines (the available options, then its config search path).
    This names the group, the unknown option and the installed ones and, for a plugin of
    this project whose distribution is not installed (``env=maniskill`` without
    goc-maniskill, ``viz=rerun`` without goc-rerun, ``solver/waypoint=auglag`` without the
    example plugin), the distribution to install (:func:`goc_framework.registry.
    not_installed`)::

        viz='nope': Could not find 'viz/nope' (no such plugin or config); installed: none, rerun

    Args:
        exc: What composing raised.

    Returns:
        The line, or ``None`` when ``exc`` is not Hydra's missing config of a group.
    """
    from hydra.errors import MissingConfigException

    if not isinstance(exc, MissingConfigException) or not exc.missing_cfg_file:
        return None
    group, _, name = str(exc.missing_cfg_file).rpartition("/")
    if not group:
        return None  # a primary config (-cn nope): Hydra's message is about that
    from goc_framework import registry
    from goc_framework.cli.hydra_configs import CONFIG_GROUPS

    options = [str(o) for o in exc.options or []]
    slot = CONFIG_GROUPS.get(group)
    hint = registry.not_installed(slot, name) if slot else None
    parent = _IN_PARENT.match(str(exc).strip())
    where = f" (in the defaults of '{parent[1]}')" if parent and "/" in parent[1] else ""
    why = hint or ("no such plugin or config" if slot else "no such config")
    listed = f"installed: {', '.join(options)}" if options else f"'{group}' has no options"
    return f"{group}={name!r}: Could not find '{group}/{name}'{where} ({why}); {listed}"

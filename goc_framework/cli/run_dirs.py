"""Run and sweep directories, checked before Hydra creates them.

A directory is usable when it is a writable directory, or when it does not exist and can be
created: its nearest existing ancestor is a writable directory, no name on the way is longer
than :data:`NAME_MAX` bytes, nothing on the way is a file or a device (``/dev/null``), it is
not under ``/proc`` or ``/sys``, and its file system has :data:`MIN_FREE_BYTES` free. A
sweep's job directory names (``hydra.sweep.subdir``) are checked for their length too.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

NAME_MAX = 255
"""The longest name of a file or directory [bytes] (Linux, macOS)."""
MIN_FREE_BYTES = 1 << 20
"""The least free space a run directory's file system must have [bytes]."""
VIRTUAL_ROOTS = ("/proc", "/sys")
"""Kernel file systems, never a run's directory."""


def directory_problem(path: str) -> str | None:
    """Why ``path`` can be neither used nor created as a writable directory (``None``: it can).

    It can when it is a writable directory, or when it does not exist, its nearest existing
    ancestor is a writable directory and no name on the way is longer than
    :data:`NAME_MAX` bytes; not under ``/proc`` or ``/sys``; with at least
    :data:`MIN_FREE_BYTES` free on its file system.
    """
    import errno

    target = Path(os.path.abspath(path))
    for part in target.parts:
        size = len(os.fsencode(part))
        if size > NAME_MAX:
            return f"the name {part[:24]}... is {size} bytes long (at most {NAME_MAX})"
    place = target
    while not os.path.lexists(place) and place != place.parent:
        place = place.parent
    real = os.path.realpath(place)
    for root in VIRTUAL_ROOTS:
        if real == root or real.startswith(root + "/") or str(target).startswith(root + "/"):
            return f"it is under {root} (a kernel file system)"
    if not os.path.exists(place):
        return f"{place} is a dangling symbolic link"
    if not os.path.isdir(place):
        what = _file_kind(os.stat(place).st_mode)
        return f"{place} is not a directory ({what})"
    if not os.access(place, os.W_OK | os.X_OK):
        try:  # a read-only file system says so
            readonly = bool(os.statvfs(place).f_flag & os.ST_RDONLY)
        except OSError:
            readonly = False
        why = "a read-only file system" if readonly else "no write permission"
        return f"{place} is not writable ({why})"
    try:
        fs = os.statvfs(place)
    except OSError:
        return None
    free = fs.f_bavail * fs.f_frsize
    if fs.f_blocks and free < MIN_FREE_BYTES:
        reason = os.strerror(errno.ENOSPC).lower()
        return f"{reason} ({free} bytes free on {place}; a run needs at least 1 MiB)"
    return None


def _file_kind(mode: int) -> str:
    """What a file that is not a directory is, for a message (``a character device``)."""
    import stat

    for test, name in (
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "a file"


def raw_override(config: Any, key: str, given: list[str]) -> str:
    """``key=VALUE`` as the user gave it (the last override of it), else as configured."""
    from omegaconf import OmegaConf

    for override in reversed(given):
        name, _, value = override.lstrip("+").partition("=")
        if name == key:
            return f"{key}={value}"
    parent, _, leaf = key.rpartition(".")
    node = OmegaConf.select(config, parent)
    raw = None
    if node is not None:
        container = OmegaConf.to_container(node, resolve=False)
        assert isinstance(container, dict)  # the parent of a dotted key is a mapping
        raw = container.get(leaf)
    return f"{key}={raw}"


def output_dir_error(config: Any, key: str, given: list[str], what: str) -> str | None:
    """The message when ``hydra.run.dir`` or ``hydra.sweep.dir`` is no usable directory.

    Args:
        config: The composed configuration (with Hydra's node).
        key: ``hydra.run.dir`` or ``hydra.sweep.dir``.
        given: The command line's overrides (the message shows the value as given).
        what: ``run directory`` or ``sweep directory``.

    Returns:
        ``hydra.run.dir=/dev/null/x cannot be the run directory: /dev/null is not a
        directory (a character device)``, or ``None`` (also when the value does not resolve
        here: Hydra reports that).
    """
    from hydra.core.utils import setup_globals
    from omegaconf import OmegaConf, open_dict

    setup_globals()  # the ${now:...} resolver
    try:
        path = str(OmegaConf.select(config, key))
    except Exception:  # an interpolation only Hydra's job can resolve
        return None
    problem = directory_problem(path)
    if problem is None and key == "hydra.sweep.dir":
        probe = config.copy()
        with open_dict(probe):
            probe.hydra.job.num = 0
            probe.hydra.job.id = "0"
        problem = subdir_problem(probe)
        if problem is not None:
            return f"{raw_override(config, 'hydra.sweep.subdir', given)} cannot be used: {problem}"
    if problem is None:
        return None
    return f"{raw_override(config, key, given)} cannot be the {what}: {problem}"


def subdir_problem(job_config: Any) -> str | None:
    """Why a job's ``hydra.sweep.subdir`` cannot be a directory name (too long a name)."""
    from omegaconf import OmegaConf

    try:
        subdir = str(OmegaConf.select(job_config, "hydra.sweep.subdir"))
    except Exception:  # resolves only inside the job (${hydra:...})
        return None
    for part in Path(subdir).parts:
        size = len(os.fsencode(part))
        if size > NAME_MAX:
            return (
                f"the job's directory name {part[:24]}... is {size} bytes long (at most {NAME_MAX})"
            )
    return None

"""The sample bags goc-bag ships, and ``goc bag-samples DIR`` to copy them out.

``samples/`` holds one short recorded episode per task of the kinematic world
(``block_stacking.mcap``, ``pick_and_pour.mcap``, ``cloth_folding.mcap``: ``make sample-bags``
writes them) and a bag laid out as a real RealSense cell writes one
(``real_robot/block_stacking``: ``tools/make_real_robot_bag.py``). They ship inside the
package, so ``+experiment=table5`` (``${goc_bag.sample:NAME}``) and the documented commands
work from any directory, with a wheel install too.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

from goc_framework.errors import ConfigError, choices

SAMPLES = ("block_stacking.mcap", "pick_and_pour.mcap", "cloth_folding.mcap", "real_robot")
"""The shipped samples: three bags and one real-robot folder."""


def samples_dir() -> Path:
    """The folder of the shipped samples (inside the installed package)."""
    return Path(str(resources.files("goc_bag").joinpath("samples")))


def sample(name: str) -> str:
    """The absolute path of the shipped sample ``name`` (the ``goc_bag.sample`` resolver).

    Args:
        name: A file or folder under ``samples/`` (``block_stacking.mcap``,
            ``real_robot/block_stacking``).

    Returns:
        Its absolute path.

    Raises:
        ConfigError: No such sample (the message lists them).
    """
    path = samples_dir() / name
    top = Path(name).parts[0] if Path(name).parts else ""
    if top not in SAMPLES or ".." in Path(name).parts or not path.exists():
        raise ConfigError(f"goc-bag ships no sample {name!r}; valid: {choices(SAMPLES)}")
    return str(path)


def bag_samples_command(args: Sequence[str]) -> int:
    """Copy goc-bag's sample bags into DIR (created; nothing in it is overwritten)."""
    parser = argparse.ArgumentParser(
        prog="goc bag-samples",
        description="Copy the sample bags goc-bag ships into DIR: "
        + ", ".join(SAMPLES)
        + ". An existing file of the same name is left as it is.",
    )
    parser.add_argument("dir", type=Path, help="where to copy them (created if missing)")
    out = parser.parse_args(list(args)).dir
    if out.exists() and not out.is_dir():
        raise ConfigError(f"goc bag-samples: {out} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        copied = [n for n in SAMPLES if _copy(samples_dir() / n, out / n)]
    except OSError as exc:  # no permission, a full disk, a name too long
        why = exc.strerror or exc
        raise ConfigError(f"goc bag-samples: cannot write into {out}: {why}") from exc
    kept = [n for n in SAMPLES if n not in copied]
    sys.stderr.write(
        f"goc bag-samples: {len(copied)} sample(s) written to {out}"
        + (f"; already there, left as they are: {', '.join(kept)}" if kept else "")
        + "\n"
    )
    return 0


def _copy(source: Path, target: Path) -> bool:
    """Copy ``source`` (a file or a folder) to ``target`` unless that exists."""
    if target.exists():
        return False
    if source.is_dir():
        shutil.copytree(source, target)
    else:
        shutil.copyfile(source, target)
    return True

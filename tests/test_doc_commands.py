"""Every ``goc`` command in README.md and docs/ works as written from an empty directory.

The commands of each page run in order in one fresh empty directory (a page is a walk-through:
a later command may read what an earlier one wrote). What "works" means per command:

- ``goc run`` / ``goc record`` / ``goc robot-sim`` (Hydra apps): the configuration composes,
  every job of a sweep included (:func:`goc_framework.cli.composition_error`, what the command
  checks before it runs anything), and every file it names (``task=*.yaml``,
  ``replay.path=``) exists; running them all would take hours (test_doc_examples.py and the
  episode tests run the examples that matter end to end);
- a line shown with ``$ `` is an error example: run for real, it exits 2 and prints the
  error the page shows (``...`` in the page stands for any text);
- ``goc plugins``, ``goc bag-samples`` and ``goc bag-info``: run for real, exit 0;
- the other commands (``report``, ``view``, ``graph``, ``compare``, ``bench``) read outputs of
  runs the page leaves to the reader: the command exists.

A block that first installs a package (``pip install ...``) is left to the test of that
package (tests/test_third_party_plugin.py runs the example plugin's commands). A line with a
placeholder (``<...>``, ``...``, ``NAME``, ``seed=S``, ``tableN``, ``path/to/``)
is skipped.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from goc_framework.cli import COMMANDS, CONF_DIR, composition_error
from goc_framework.cli.commands import GROUP
from goc_framework.cli.hydra_configs import register_plugin_configs
from goc_framework.registry import available

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
PLACEHOLDER = re.compile(r"<[^>]*>|\.\.\.|path/to/|\bNAME\b|=S\b|HEAD:|\ba\.mcap|mypkg|\btableN")
HYDRA_APPS = {"run": "config", "record": "goc_record", "robot-sim": "goc_robot_sim"}
RUN_FOR_REAL = {"plugins", "bag-samples", "bag-info"}
FILE_KEYS = ("replay.path", "task")


@dataclass(frozen=True)
class Command:
    """One ``goc`` line of a page: its arguments, and the error the page shows after it."""

    argv: tuple[str, ...]
    error_example: bool
    shown: str


def commands(page: Path) -> list[Command]:
    """The ``goc`` commands of ``page``'s fenced blocks, in order (continuations joined)."""
    out = []
    for body in re.findall(r"^```[^\n]*\n(.*?)^```", page.read_text(), re.S | re.M):
        lines = body.replace("\\\n", " ").splitlines()
        if any(ln.strip().startswith("pip install") for ln in lines):
            continue
        for i, line in enumerate(lines):
            text = line.strip()
            example = text.startswith("$ goc ")
            if example:
                text = text[2:]
            if not text.startswith("goc ") or PLACEHOLDER.search(text.split("#", 1)[0]):
                continue
            shown = lines[i + 1].strip() if example and i + 1 < len(lines) else ""
            out.append(Command(tuple(shlex.split(text, comments=True)), example, shown))
    return out


CASES = [pytest.param(commands(page), id=page.name) for page in PAGES if commands(page)]


def goc(argv: tuple[str, ...], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "goc_framework.cli", *argv[1:]],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
    )


def named_files(args: tuple[str, ...]) -> list[str]:
    """The files a command line names by :data:`FILE_KEYS` (``task=`` only as a path)."""
    out = []
    for arg in args:
        key, _, value = arg.lstrip("+").partition("=")
        if key in FILE_KEYS and ("/" in value or value.endswith((".yaml", ".mcap"))):
            out.extend(v for v in value.split(",") if v)
    return out


def check(cmd: Command, cwd: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    name, args = cmd.argv[1], cmd.argv[2:]
    where = " ".join(cmd.argv)
    if cmd.error_example:
        res = goc(cmd.argv, cwd)
        assert res.returncode == 2, f"{where}: exit {res.returncode}\n{res.stderr}"
        pieces = [p.strip() for p in cmd.shown.split("...") if p.strip()]
        err = res.stderr
        for piece in pieces:
            assert piece in err, f"{where}: the page shows {cmd.shown!r}; the tool says {err}"
            err = err[err.index(piece) + len(piece) :]
        return
    if name in HYDRA_APPS:
        monkeypatch.chdir(cwd)
        register_plugin_configs([CONF_DIR], lazy=True)  # as run_hydra does first
        assert composition_error(list(args), HYDRA_APPS[name]) is None, where
        for path in named_files(args):
            assert (cwd / path).exists(), f"{where}: {path} does not exist in an empty directory"
        return
    if name in RUN_FOR_REAL:
        res = goc(cmd.argv, cwd)
        assert res.returncode == 0, f"{where}: exit {res.returncode}\n{res.stderr}"
        return
    assert name in COMMANDS or name in available(GROUP), f"{where}: no command {name!r}"


@pytest.mark.parametrize("cmds", CASES)
def test_commands_work_from_an_empty_directory(
    cmds: list[Command], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cwd = tmp_path / "empty"
    cwd.mkdir()
    for cmd in cmds:
        check(cmd, cwd, monkeypatch)


def test_the_pages_have_commands_to_check() -> None:
    counted = sum(len(c.values[0]) for c in CASES)  # type: ignore[union-attr]
    assert counted >= 50, counted
    assert not any(".venv/bin/goc" in p.read_text() for p in PAGES), "works only in the checkout"

"""Sub-commands of ``goc`` that plugins register under the ``goc_framework.commands`` group.

A distribution adds ``goc NAME`` with an entry point whose object is a callable taking the
command's arguments (everything after ``NAME``) and returning the exit status::

    [project.entry-points."goc_framework.commands"]
    record = "goc_bag.command:record_command"

The first line of the callable's docstring is its one-line help in ``goc --help``, so the
module it lives in should import little at module level. A command raising
:class:`~goc_framework.errors.GocError` exits 2 with its message, as the built-in commands
do. Built-in command names cannot be taken over by a plugin.
"""

from __future__ import annotations

import textwrap
from collections.abc import Callable
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from goc_framework import registry
from goc_framework.errors import PluginError

GROUP = "goc_framework.commands"
"""The entry-point group of ``goc`` sub-commands."""

PROVIDED_BY = {"record": "goc-bag", "view": "goc-rerun"}
"""Commands of this project's own plugin distributions, named when one is not installed."""

CommandFunction = Callable[[list[str]], Any]
"""A sub-command: its arguments in, its exit status (``None``: 0) out."""


class CommandLoadError(PluginError):
    """A registered command whose entry point cannot be loaded or is not callable.

    Attributes:
        reason: What is wrong, without the command's name.
    """

    def __init__(self, where: str, reason: str) -> None:
        super().__init__(f"{where} {reason}")
        self.reason = reason


def plugin_commands(builtin: set[str] | frozenset[str] = frozenset()) -> dict[str, EntryPoint]:
    """Registered commands by name (no import), leaving out the ``builtin`` names."""
    return {ep.name: ep for ep in entry_points(group=GROUP) if ep.name not in builtin}


def describe(ep: EntryPoint) -> str:
    """``"goc-bag 0.1.0"``: the distribution that registers a command (or its entry point)."""
    dist = ep.dist
    return f"{dist.name} {dist.version}" if dist else ep.value


def load_command(ep: EntryPoint) -> CommandFunction:
    """Import a command's callable.

    Raises:
        CommandLoadError: The import fails or the object is not callable; the message
            names the command, its entry point and its distribution.
    """
    where = f"command {ep.name!r} ({ep.value}, from {describe(ep)})"
    try:
        func = registry.load_entry_point(ep)
    except Exception as exc:  # a broken plugin must not break goc
        raise CommandLoadError(where, f"fails to load: {type(exc).__name__}: {exc}") from exc
    if not callable(func):
        raise CommandLoadError(where, f"is not callable: {type(func).__name__}")
    return func


def one_line_help(ep: EntryPoint) -> str:
    """The first line of a command's docstring, or why it cannot be loaded."""
    try:
        func = load_command(ep)
    except CommandLoadError as exc:
        return f"BROKEN, {exc.reason}"
    doc = (func.__doc__ or "").strip()
    return doc.splitlines()[0].strip() if doc else "(no description)"


def help_lines(builtin: set[str] | frozenset[str], width: int = 88) -> list[str]:
    """The ``plugin commands`` block of ``goc --help``: each registered command's help.

    Commands of :data:`PROVIDED_BY` that no installed distribution registers are listed
    with the distribution to install.

    Args:
        builtin: Names of the built-in commands (left out).
        width: Line width to wrap at; the help starts in column 20, as the built-ins' does.
    """
    found = plugin_commands(builtin)
    lines = []
    for name in sorted(set(found) | (set(PROVIDED_BY) - set(builtin))):
        if name in found:
            text = f"{one_line_help(found[name])} ({describe(found[name])})"
        else:
            text = f"not installed: provided by the {PROVIDED_BY[name]} distribution"
        lines += textwrap.wrap(
            text, width, initial_indent=f"  {name:<17} ", subsequent_indent=" " * 20
        )
    return lines


def not_installed_message(name: str) -> str | None:
    """The error for a known plugin command whose distribution is missing, else ``None``."""
    dist = PROVIDED_BY.get(name)
    if dist is None:
        return None
    return (
        f"goc {name} is provided by the {dist} distribution, which is not installed; "
        f"install it (pip install {dist}, or from a checkout: "
        f"pip install -c constraints.txt -e plugins/{dist.replace('-', '_')})"
    )

"""The exception hierarchy: every error this framework raises derives from :class:`GocError`."""

from __future__ import annotations

from collections.abc import Iterable


class GocError(Exception):
    """Root of every error raised by goc-framework."""


class TaskFileError(GocError):
    """A task graph file (or dictionary) is invalid.

    Attributes:
        source: The file (or ``"<dict>"``) the task came from.
        entry: A short path to the offending entry, e.g. ``"nodes[3].constraints[0]"``.
    """

    def __init__(self, source: str, entry: str, message: str) -> None:
        self.source = source
        self.entry = entry
        super().__init__(f"{source}: {entry}: {message}" if entry else f"{source}: {message}")


class ConfigError(GocError):
    """A run configuration names something that does not exist or has a bad value."""


class PluginError(GocError):
    """A plugin is unknown or fails to load."""


class SolverError(GocError):
    """A solver backend failed in a way the caller must handle."""


def choices(names: Iterable[str]) -> str:
    """Format valid choices for an error message.

    Args:
        names: The valid names.

    Returns:
        ``"a, b, c"`` sorted, or ``"(none)"``.
    """
    listed = sorted(set(names))
    return ", ".join(listed) if listed else "(none)"


class ParameterError(ConfigError):
    """A bad value of one parameter, named relative to what it configures (``max_iter``).

    Attributes:
        name: The parameter (or its key so far: ``solver.waypoint.max_iter``).
        detail: The message after the name (`` must be an integer >= 1, got 0``).
    """

    def __init__(self, name: str, detail: str) -> None:
        self.name = name
        self.detail = detail
        super().__init__(f"{name}{detail}")

    def under(self, prefix: str) -> ParameterError:
        """The same error, its parameter named under the config key ``prefix``.

        Args:
            prefix: The config key of what the parameter configures (``solver.waypoint``).

        Returns:
            The error for ``prefix.name`` (``solver.waypoint.max_iter must be ...``).
        """
        return ParameterError(f"{prefix}.{self.name}", self.detail)

"""An example third-party plugin package for goc-framework."""

from pathlib import Path


def task_dir() -> Path:
    """The task graphs this package ships."""
    return Path(__file__).parent / "tasks"

"""An example third-party plugin package for goc-framework."""

from importlib import resources
from pathlib import Path


def task_dir() -> Path:
    """The task graphs this package ships (``goc_example_plugin/tasks/``)."""
    return Path(str(resources.files(__name__).joinpath("tasks")))

"""goc-framework: Graph-of-Constraints MPC for reactive multi-agent task and motion planning."""

from goc_framework.traversal import AgentPaths, agent_paths
from goc_framework.errors import GocError, TaskFileError
from goc_framework.graph import TaskGraph
from goc_framework.task_file import load_task

__all__ = ["AgentPaths", "GocError", "TaskFileError", "TaskGraph", "agent_paths", "load_task"]
__version__ = "0.1.0"

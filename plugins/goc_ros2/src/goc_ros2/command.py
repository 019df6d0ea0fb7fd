"""``goc robot-sim``: goc-ros2's sub-command (``goc_framework.commands``).

``goc --help`` imports this module for the command's one-line help, so it imports nothing
heavy at module level.
"""

from __future__ import annotations


def robot_sim_command(args: list[str]) -> int:
    """Serve a world as a simulated ROS 2 cell over DDS until max_time or SIGTERM/Ctrl-C.

    Args:
        args: Hydra overrides, as for ``goc run`` plus the ``robot_sim`` node
            (``goc_ros2/conf/goc_robot_sim.yaml``: ``robot_sim.domain_id``,
            ``robot_sim.sim_time``, ...).

    Returns:
        The exit status: 0 when the episode ended (its verdict in ``verdict.json``), 2 for
        bad input.
    """
    from goc_framework.cli import run_hydra
    from goc_ros2.robot_sim import robot_sim_job

    return run_hydra(args, config_name="goc_robot_sim", job=robot_sim_job, prog="goc robot-sim")

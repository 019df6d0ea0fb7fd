"""``goc record`` and ``goc bag-info``: goc-bag's sub-commands (``goc_framework.commands``).

``goc --help`` imports this module for the command's one-line help, so it imports nothing
heavy at module level.
"""

from __future__ import annotations


def record_command(args: list[str]) -> int:
    """Run one episode like `goc run` and write it as a ROS 2 bag (rosbag2) at record.path.

    Args:
        args: Hydra overrides, as for ``goc run`` (``record.path`` defaults to the rosbag2
            directory ``<run dir>/run``; see ``goc_bag/conf/goc_record.yaml``).

    Returns:
        The exit status.
    """
    from goc_bag.record import record_job
    from goc_framework.cli import run_hydra

    return run_hydra(args, config_name="goc_record", job=record_job, prog="goc record")


def bag_info_command(args: list[str]) -> int:
    """Print what a replay of a bag would read: topics, cameras, tf, joints, what is missing.

    Args:
        args: ``BAG [--profile goc|realsense] [--agents a,b] [--arm MAPPING]``.

    Returns:
        The exit status.
    """
    from goc_bag.info import bag_info

    return bag_info(args)

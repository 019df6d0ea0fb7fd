"""Hydra configs of goc-ros2 (on the search path through the ``goc_framework.configs`` entry point).

``goc_robot_sim.yaml`` is ``goc robot-sim``'s primary config; ``env/`` holds ``env=ros2``.
"""

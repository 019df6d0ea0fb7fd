"""ManiSkill3/SAPIEN worlds for goc-framework (``env=maniskill``).

Importing this package is cheap; :mod:`goc_maniskill.envs` (imported by the world) registers
the project's ManiSkill environments.
"""

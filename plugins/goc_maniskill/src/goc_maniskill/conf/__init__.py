"""Hydra configs of goc-maniskill: the ManiSkill sweeps of Tables I-III.

``+experiment=tableN_maniskill``; on Hydra's search path through the ``goc_framework.configs``
entry point.
"""

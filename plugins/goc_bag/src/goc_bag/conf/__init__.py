"""Hydra configs of goc-bag (on the search path through the ``goc_framework.configs`` entry point).

Importing this package (Hydra does, to read the YAML files in it) registers the OmegaConf
resolver ``goc_bag.recorded`` that ``env/replay.yaml`` uses to take the task and seed from
the bag's scene metadata.
"""

from __future__ import annotations

from omegaconf import OmegaConf

from goc_bag.metadata import recorded

if not OmegaConf.has_resolver("goc_bag.recorded"):
    OmegaConf.register_new_resolver("goc_bag.recorded", recorded)

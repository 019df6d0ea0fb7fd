"""Hydra configs of goc-bag (on the search path through the ``goc_framework.configs`` entry point).

Importing this package (Hydra does, to read the YAML files in it) registers two OmegaConf
resolvers: ``goc_bag.recorded``, which ``env/replay.yaml`` uses to take the task and seed from
the bag's scene metadata, and ``goc_bag.sample``, the path of a sample bag goc-bag ships
(``experiment/table5.yaml``'s default bags).
"""

from __future__ import annotations

from omegaconf import OmegaConf

from goc_bag.metadata import recorded
from goc_bag.samples import sample

if not OmegaConf.has_resolver("goc_bag.recorded"):
    OmegaConf.register_new_resolver("goc_bag.recorded", recorded)
if not OmegaConf.has_resolver("goc_bag.sample"):
    OmegaConf.register_new_resolver("goc_bag.sample", sample)

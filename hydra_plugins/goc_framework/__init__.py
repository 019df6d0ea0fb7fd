"""Hydra plugins of goc-framework (found through the ``hydra_plugins`` namespace)."""

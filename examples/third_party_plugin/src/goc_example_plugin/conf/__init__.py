"""YAML configs of the example plugin (on Hydra's search path)."""

"""The built-in perception sources: ground truth, degraded, ``rgbd`` and ``klt``."""

"""The kinematic multi-gripper world of goc-framework."""

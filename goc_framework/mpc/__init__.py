"""GoC-MPC itself: the cycle of paper Algorithm 1, its options, the planner plugin."""

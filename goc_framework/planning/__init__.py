"""What a planner builds each cycle (paper Sec. III-C).

Observed keypoints, per-agent paths, the assignment search, splines and the three subproblems.
"""

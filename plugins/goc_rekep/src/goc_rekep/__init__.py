"""A ReKep-style baseline planner for goc-framework (``planner=rekep``).

ReKep (Huang et al., 2024) executes one *sequence* of stages with a static assignment of
agents: the graph of constraints is linearised into a topological order
(:mod:`goc_rekep.stages`), and each stage solves a subgoal (:mod:`goc_rekep.subgoal`) and a
path to it (:mod:`goc_rekep.path`), with dual annealing on the first iteration of a stage and
warm-started SLSQP afterwards (:mod:`goc_rekep.optimize`). A violated path constraint sends
the sequence back to the stage that grasped (:mod:`goc_rekep.planner`).
"""

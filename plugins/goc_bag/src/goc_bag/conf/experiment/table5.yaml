# @package _global_
# Paper Table V: GoC-MPC cycle times on recorded runs, replayed from ROS 2 bags (MCAP) through
# the perception source each bag was recorded with. Per task: Max Time, Avg. Time, Success.
# `goc run -m +experiment=table5` (from the repository root) replays the sample bags under
# tests/data/ (`make sample-bags` regenerates them); record more with `goc record ...` and
# sweep them: `goc run -m +experiment=table5 replay.path=a.mcap,b.mcap`.
defaults:
  - override /perception: replay

hydra:
  sweep:
    dir: outputs/experiments/table5
    subdir: ${hydra.job.num}-${task}-${seed}
  sweeper:
    params:
      replay.path: >-
        tests/data/block_stacking.mcap,tests/data/pick_and_pour.mcap,tests/data/cloth_folding.mcap

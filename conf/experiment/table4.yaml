# @package _global_
# Paper Table IV: scalability of GoC-MPC, (objects, agents) in {5,8,11} x {2,3,4}, 5 seeds,
# and the larger teams beyond the paper: (15, 4), (20, 6), (30, 8), (50, 10).
max_time: 400.0   # [s] of world time per episode (the default is 60); docs/running.md quotes it
hydra:
  sweep:
    dir: outputs/experiments/table4
    subdir: ${task}-${seed}
  sweeper:
    params:
      task: >-
        multi_stacking_5x2,multi_stacking_8x2,multi_stacking_11x2,multi_stacking_5x3,
        multi_stacking_8x3,multi_stacking_11x3,multi_stacking_5x4,multi_stacking_8x4,
        multi_stacking_11x4,multi_stacking_15x4,multi_stacking_20x6,multi_stacking_30x8,
        multi_stacking_50x10
      seed: range(0,5)

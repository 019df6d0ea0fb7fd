# @package _global_
# Paper Table III: block stacking with a knock-out disturbance, 10 seeds each.
task: block_stacking
defaults:
  - override /disturbance: knock_out
hydra:
  sweep:
    dir: outputs/experiments/table3
    subdir: ${planner.name}-${seed}
  sweeper:
    params:
      planner: goc_mpc,rekep
      seed: range(0,10)

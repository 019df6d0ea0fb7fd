# @package _global_
# Paper Table III: block stacking with disturbances (disturbance=mix: a held block knocked
# out, then an untouched block moved to a random spot), 10 seeds each.
#   goc run -m +experiment=table3        then        goc report outputs/experiments/table3
task: block_stacking
defaults:
  - override /disturbance: mix
hydra:
  sweep:
    dir: outputs/experiments/table3
    subdir: ${planner.name}-${seed}
  sweeper:
    params:
      planner: goc_mpc,rekep
      seed: range(0,10)

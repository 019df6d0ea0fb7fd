# @package _global_
# Paper Table II: pick-and-pour, GoC-MPC vs the ReKep-style baseline, 10 seeds each.
task: pick_and_pour
hydra:
  sweep:
    dir: outputs/experiments/table2
    subdir: ${planner.name}-${seed}
  sweeper:
    params:
      planner: goc_mpc,rekep
      seed: range(0,10)

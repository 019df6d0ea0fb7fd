# @package _global_
# Paper Table I: block stacking, GoC-MPC vs the ReKep-style baseline, 10 seeds each.
#   goc run -m +experiment=table1        then        goc report outputs/experiments/table1
task: block_stacking
hydra:
  sweep:
    dir: outputs/experiments/table1
    subdir: ${planner.name}-${seed}
  sweeper:
    params:
      planner: goc_mpc,rekep
      seed: range(0,10)

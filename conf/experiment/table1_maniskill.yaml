# @package _global_
# Paper Table I: block stacking, GoC-MPC vs the ReKep-style baseline, 10 seeds each, in ManiSkill.
#   goc run -m +experiment=table1_maniskill   then   goc report outputs/experiments/table1_maniskill
defaults:
  - override /env: maniskill
task: block_stacking
hydra:
  sweep:
    dir: outputs/experiments/table1_maniskill
    subdir: ${planner.name}-${seed}
  sweeper:
    params:
      planner: goc_mpc,rekep
      seed: range(0,10)

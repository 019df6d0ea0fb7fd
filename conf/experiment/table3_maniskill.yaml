# @package _global_
# Paper Table III: block stacking with a knock-out disturbance, 10 seeds each, in ManiSkill.
#   goc run -m +experiment=table3_maniskill   then   goc report outputs/experiments/table3_maniskill
task: block_stacking
defaults:
  - override /env: maniskill
  - override /disturbance: knock_out
hydra:
  sweep:
    dir: outputs/experiments/table3_maniskill
    subdir: ${planner.name}-${seed}
  sweeper:
    params:
      planner: goc_mpc,rekep
      seed: range(0,10)

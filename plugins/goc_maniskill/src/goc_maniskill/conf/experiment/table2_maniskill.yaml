# @package _global_
# Paper Table II: pick-and-pour, GoC-MPC vs the ReKep-style baseline, 10 seeds each, in ManiSkill.
#   goc run -m +experiment=table2_maniskill   then   goc report outputs/experiments/table2_maniskill
defaults:
  - override /env: maniskill
task: pick_and_pour
hydra:
  sweep:
    dir: outputs/experiments/table2_maniskill
    subdir: ${planner.name}-${seed}
  sweeper:
    params:
      planner: goc_mpc,rekep
      seed: range(0,10)

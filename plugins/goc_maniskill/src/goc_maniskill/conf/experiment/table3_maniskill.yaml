# @package _global_
# Paper Table III: block stacking with disturbances, 10 seeds each, in ManiSkill. The paper's
# disturbance setting, "objects pushed from robot hands or object locations altered", is
# disturbance=mix: a held block knocked out, then an untouched block put down at a random
# spot (conf/disturbance/mix.yaml). disturbance=knock_out gives the knock-out alone.
#   goc run -m +experiment=table3_maniskill   then   goc report outputs/experiments/table3_maniskill
task: block_stacking
defaults:
  - override /env: maniskill
  - override /disturbance: mix
hydra:
  sweep:
    dir: outputs/experiments/table3_maniskill
    subdir: ${planner.name}-${seed}
  sweeper:
    params:
      planner: goc_mpc,rekep
      seed: range(0,10)

# @package _global_
# Paper Table I: block stacking, GoC-MPC vs the ReKep-style baseline, 10 seeds each, in ManiSkill,
# from visual observations as in the paper (perception=rgbd: two cameras, keypoints from
# segmentation and depth; perception=ground_truth reads the simulator's poses instead).
#   goc run -m +experiment=table1_maniskill   then   goc report outputs/experiments/table1_maniskill
defaults:
  - override /env: maniskill
  - override /perception: rgbd
task: block_stacking
hydra:
  sweep:
    dir: outputs/experiments/table1_maniskill
    subdir: ${planner.name}-${seed}
  sweeper:
    params:
      planner: goc_mpc,rekep
      seed: range(0,10)

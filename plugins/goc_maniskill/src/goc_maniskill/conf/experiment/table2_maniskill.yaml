# @package _global_
# Paper Table II: pick-and-pour, GoC-MPC vs the ReKep-style baseline, 10 seeds each, in ManiSkill,
# from visual observations as in the paper (perception=rgbd: two cameras, keypoints from the
# segmenter's masks and depth, the container's handle from its estimated pose;
# perception.segmenter=color reads colour and depth only; perception=ground_truth reads the
# simulator's poses instead).
#   goc run -m +experiment=table2_maniskill   then   goc report outputs/experiments/table2_maniskill
defaults:
  - override /env: maniskill
  - override /perception: rgbd
task: pick_and_pour
hydra:
  sweep:
    dir: outputs/experiments/table2_maniskill
    subdir: ${planner.name}-${seed}
  sweeper:
    params:
      planner: goc_mpc,rekep
      seed: range(0,10)

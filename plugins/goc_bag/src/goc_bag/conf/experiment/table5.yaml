# @package _global_
# Paper Table V: GoC-MPC cycle times on recorded runs, replayed from ROS 2 bags (MCAP) through
# the perception source each bag was recorded with. Per task: Max Time, Avg. Time, Success.
# `goc run -m +experiment=table5` (from any directory) replays the three sample bags goc-bag
# ships (goc_bag/samples/; `make sample-bags` regenerates them), each a few hundred kB; each
# replay takes its task from its bag, so `goc report` gives each task its own row. Record
# more with `goc record ...` and sweep them: `goc run -m +experiment=table5
# replay.path=a.mcap,b.mcap` (paths given so are relative to the directory goc runs in).
# ${goc_bag.sample:NAME} is a sample's absolute path inside the installed package (a wheel
# install too); Hydra resolves it when it instantiates the sweeper, before any job runs.
defaults:
  - override /perception: replay

hydra:
  sweep:
    dir: outputs/experiments/table5
    subdir: ${hydra.job.num}-${task}-${seed}
  sweeper:
    params:
      replay.path: >-
        ${goc_bag.sample:block_stacking.mcap},
        ${goc_bag.sample:pick_and_pour.mcap},
        ${goc_bag.sample:cloth_folding.mcap}

# @package _global_
# Paper Table V: GoC-MPC cycle times on recorded runs, replayed from ROS 2 bags (MCAP) through
# the perception source each bag was recorded with. Per task: Max Time, Avg. Time, Success.
# `goc run -m +experiment=table5` (from any directory) replays the three sample bags under the
# checkout's tests/data/ (`make sample-bags` regenerates them), each a few hundred kB; each
# replay takes its task from its bag, so `goc report` gives each task its own row. Record
# more with `goc record ...` and sweep them: `goc run -m +experiment=table5
# replay.path=a.mcap,b.mcap` (paths given so are relative to the directory goc runs in).
#
# The default paths are absolute, composed from where the checkout's conf/ lies:
# hydra.runtime.config_sources[1] is Hydra's "main" source (after its own, "hydra"), the
# directory `goc run` composes from; one level up is the repository root of an editable
# install (pip install -e .). Hydra resolves the interpolation when it instantiates the
# sweeper, before any job runs, so each job's replay.path is already absolute. A wheel install
# has no tests/data/: give replay.path=... there.
defaults:
  - override /perception: replay

hydra:
  sweep:
    dir: outputs/experiments/table5
    subdir: ${hydra.job.num}-${task}-${seed}
  sweeper:
    params:
      replay.path: >-
        ${hydra.runtime.config_sources.1.path}/../tests/data/block_stacking.mcap,
        ${hydra.runtime.config_sources.1.path}/../tests/data/pick_and_pour.mcap,
        ${hydra.runtime.config_sources.1.path}/../tests/data/cloth_folding.mcap

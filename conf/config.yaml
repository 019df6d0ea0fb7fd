# goc run: one episode. Every key is overridable on the command line (key=value).
# _self_ first: a group option may set top-level keys (perception=replay takes the task and
# seed from its bag); the command line overrides everything.
defaults:
  - _self_
  - env: kinematic
  - planner: goc_mpc
  - solver/waypoint: sqp
  - solver/timing: varpro
  - solver/horizon: piqp
  - perception: ground_truth
  - disturbance: none
  - viz: none             # viz=rerun: <run dir>/run.rrd for the Rerun viewer (docs/viz.md)

task: block_stacking     # a name from tasks/ or a path to a task YAML file
seed: 0
max_time: 60.0           # [s] of world time
record_problems: false   # save every subproblem to problems.pkl.gz (for goc compare)
video: false             # record the episode as <run dir>/video.mp4 (rendering worlds: maniskill)
skip_finished: null      # skip a job whose run dir holds a finished run of the same config
                         #   (null: true in a multirun, false in a single run)
progress: null           # progress bars on stderr (null: when stderr is a terminal; an
                         #   episode's bar only outside multiruns)

hydra:
  run:
    dir: outputs/runs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}      # the job's overrides are in <subdir>/.hydra/overrides.yaml
  job:
    chdir: false
  callbacks:
    goc_sweep:                    # absolute sweep dir, jobs progress bar, failure summary
      _target_: goc_framework.experiments.sweep.SweepCallback

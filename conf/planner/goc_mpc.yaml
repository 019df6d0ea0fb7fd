# GoC-MPC (paper Algorithm 1); fields of goc_framework.cycle.CycleOptions.
name: goc_mpc
cutoff: 0.1
epsilon: 0.005
horizon_steps: 10
horizon_dt: 0.05
accel_weight: 1.0
sync_gap: 0.5
min_distance: 0.08
reassign_period: 20
infeasible_patience: 40
return_home: true

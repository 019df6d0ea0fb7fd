# Hydra's Ray launcher, connecting to a running Ray cluster:
#   goc run -m hydra/launcher=ray_cluster hydra.launcher.ray.init.address=HEAD_IP:6379 seed=range(10)
# (plain hydra/launcher=ray starts a local Ray instance instead). The launcher asks for a
# small object store by default, which ray.init refuses when it connects to an existing
# cluster: the cluster's own setting applies.
defaults:
  - ray

ray:
  init:
    address: ???
    object_store_memory: null
  remote:
    num_cpus: 1

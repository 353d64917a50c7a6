# @package _global_
# Ray (local or an existing cluster) via hydra-ray-launcher: `pip install avid_rl[cluster]`.
#   avid-rl -m +launcher=ray hydra.launcher.ray.init.address=auto method=bc,bco
defaults:
  - override /hydra/launcher: ray
hydra:
  launcher:
    ray:
      init:
        address: null      # null: start a local Ray; "auto": join the running cluster
      remote:
        num_cpus: 2
        num_gpus: 0
        max_calls: 1       # a fresh worker process per job (MuJoCo/EGL state)

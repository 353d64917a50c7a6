# @package _global_
# Jobs in parallel worker processes on this machine (hydra-joblib-launcher).
#   avid-rl -m +launcher=joblib hydra.launcher.n_jobs=2 method=bc,bco
defaults:
  - override /hydra/launcher: joblib
hydra:
  launcher:
    n_jobs: 2          # parallel jobs (2-core machine: 2)
    backend: loky      # separate processes: torch/MuJoCo state is not shared
    prefer: processes
    verbose: 0

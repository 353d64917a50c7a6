# @package _global_
# Each job in its own local process through submitit's LocalExecutor (the smoke sweep).
# Jobs start together; every job's stdout/stderr land in <sweep dir>/.submitit/.
#   avid-rl -m +launcher=submitit_local method=bc,bco task=coffee
defaults:
  - override /hydra/launcher: submitit_local
hydra:
  launcher:
    timeout_min: 60
    cpus_per_task: 1
    gpus_per_node: 0
    tasks_per_node: 1
    mem_gb: 4
    nodes: 1
    submitit_folder: ${hydra.sweep.dir}/.submitit/%j

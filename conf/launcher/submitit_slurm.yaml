# @package _global_
# One Slurm job per run (array job) through submitit. Set partition/account for your
# cluster, e.g.  avid-rl -m +launcher=submitit_slurm hydra.launcher.partition=gpu ...
defaults:
  - override /hydra/launcher: submitit_slurm
hydra:
  launcher:
    timeout_min: 240
    cpus_per_task: 4
    gpus_per_node: 1
    tasks_per_node: 1
    mem_gb: 16
    nodes: 1
    partition: null
    account: null
    qos: null
    constraint: null
    array_parallelism: 32
    submitit_folder: ${hydra.sweep.dir}/.submitit/%j
    setup: []          # shell lines run before each job, e.g. ["source .venv/bin/activate"]

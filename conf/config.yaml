# avid_rl main job. Every group is swappable from the command line, e.g.
#   avid-rl task=cup_retrieval translator=identity planner=torchrl_cem oracle=noisy
# The preset (smoke | quick | paper) sets data budgets and model sizes and is applied
# last, so explicit overrides on the command line still win over it.
defaults:
  - _self_
  - task: coffee
  - translator: cyclegan
  - world_model: default
  - classifier: default
  - planner: cem
  - oracle: sim
  - algorithm: avid
  - method: avid
  - preset: quick

seed: 0
device: cpu
# Artefacts of each phase are cached under here by a hash of the config they depend on,
# so a rerun (or another run sharing a phase) reuses them instead of recomputing.
cache_dir: ${oc.env:AVID_RL_CACHE,outputs/cache}

env:
  image_size: 64
  control_timestep: 0.05
  shadows: false
  # end-effector workspace bounds (metres, world frame)
  workspace:
    low: [-0.30, 0.30, 0.03]
    high: [0.30, 0.85, 0.45]

hydra:
  run:
    dir: outputs/runs/${task.name}/${preset.name}/${method.name}/seed${seed}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.override_dirname}
  job:
    chdir: false

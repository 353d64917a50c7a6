# TorchRL's WandbLogger (`pip install wandb`). Offline by default: runs stay under
# <dir>/<component>/wandb until `wandb sync`; set logger.build.offline=false to stream.
name: wandb
requires: wandb            # checked at start-up (fail fast)
dir_arg: save_dir
build:
  _target_: torchrl.record.loggers.WandbLogger
  _partial_: true
  offline: true
  project: avid_rl

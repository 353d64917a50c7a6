# TorchRL's TensorboardLogger: event files under <dir>/<component>/ (`pip install tensorboard`);
# view with `tensorboard --logdir outputs`.
name: tensorboard
requires: tensorboard            # checked at start-up (fail fast)
dir_arg: log_dir
build:
  _target_: torchrl.record.loggers.TensorboardLogger
  _partial_: true

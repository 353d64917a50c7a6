# TorchRL's CSVLogger (the default; no extra package): <dir>/<component>/scalars/<component>/<scalar>.csv
name: csv
dir_arg: log_dir               # which constructor argument receives the run's folder
build:
  _target_: torchrl.record.loggers.CSVLogger
  _partial_: true

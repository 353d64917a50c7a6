# TorchRL's MLFlowLogger (`pip install mlflow`): a file store at <dir>/<component>/mlruns
# unless logger.tracking_uri points at a server (e.g. http://mlflow.example:5000).
name: mlflow
requires: mlflow            # checked at start-up (fail fast)
dir_arg: tracking_uri
tracking_uri: null             # null: a local file store in the component's folder
build:
  _target_: torchrl.record.loggers.MLFlowLogger
  _partial_: true

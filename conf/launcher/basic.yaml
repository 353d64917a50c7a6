# @package _global_
# Hydra's own launcher: the multirun's jobs one after another in this process.
#   avid-rl -m +launcher=basic method=bc,bco task=coffee
defaults:
  - override /hydra/launcher: basic

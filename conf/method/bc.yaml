# Behavioural cloning from scripted robot demos (pixels + actions). Table I: robot obs and
# actions, not stage-aware, no pretraining or online data.
# Sizes per preset live in `preset_sizes`; the flat keys below read them through
# interpolation, so `method.train_steps=500` on the command line still wins.
name: bc
_target_: avid_rl.methods.bc.BCRunner
assumptions: {stage_aware: false, human_obs: false, robot_obs: true, robot_actions: true}
preset_sizes:
  smoke: {train_steps: 3, batch_size: 8, eval_trials: 2, eval_steps: 8}
  quick: {train_steps: 1000, batch_size: 32}
  paper: {train_steps: 5000}
train_steps: ${oc.select:method.preset_sizes.${preset.name}.train_steps,1000}
batch_size: ${oc.select:method.preset_sizes.${preset.name}.batch_size,64}
lr: 1.0e-3
loss: mse          # mse | nll (Gaussian with a learned diagonal std)
channels: 16
hidden: 64
augment_pad: 2     # random-shift augmentation (pixels)
eval:
  # the preset size if set, else algorithm.eval.trials, else 10 (the paper's N)
  trials: ${oc.select:method.preset_sizes.${preset.name}.eval_trials,${oc.select:algorithm.eval.trials,null}}
  # null: algorithm.eval.max_steps, else task.demo_steps
  max_steps: ${oc.select:method.preset_sizes.${preset.name}.eval_steps,null}

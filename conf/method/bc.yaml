# Behavioural cloning from scripted robot demos (pixels + actions). Table I: robot obs and
# actions, not stage-aware, no pretraining or online data.
# Sizes per preset live in the presets (`sizes.bc`); the flat keys below read them
# through interpolation, so `method.train_steps=500` on the command line still wins.
name: bc
_target_: avid_rl.methods.bc.BCRunner
assumptions: {stage_aware: false, human_obs: false, robot_obs: true, robot_actions: true}
train_steps: ${sizes.bc.train_steps}
batch_size: ${sizes.bc.batch_size}
lr: 1.0e-3
loss: mse          # mse | nll (Gaussian with a learned diagonal std)
channels: 16
hidden: 64
augment_pad: 2     # random-shift augmentation (pixels)
eval:
  # the preset size if set, else algorithm.eval.trials, else 10 (the paper's N)
  trials: ${sizes.bc.eval_trials}
  # null: algorithm.eval.max_steps, else task.demo_steps
  max_steps: ${sizes.bc.eval_steps}

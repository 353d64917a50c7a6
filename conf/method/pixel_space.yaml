# Pixel-space ablation (deep visual foresight): action-conditioned next-frame predictor on
# random robot data, per-stage pixel classifiers from translated instruction frames, CEM in
# pixel space, evaluated by AVID's own stage machine (algorithm.alpha, K, attempt_steps,
# eval.max_tries). Not trained online (as in the paper). Table I: stage-aware, human obs.
name: pixel_space
_target_: avid_rl.methods.pixel_space.PixelSpaceRunner
assumptions: {stage_aware: true, human_obs: true, robot_obs: false, robot_actions: false}
preset_sizes:
  smoke: {dynamics_steps: 3, classifier_steps: 3, batch_size: 8, num_candidates: 8,
          num_elites: 2, iterations: 1, horizon: 2, replan_every: 2, eval_trials: 2}
  quick: {dynamics_steps: 800, classifier_steps: 400, num_candidates: 32, num_elites: 4,
          iterations: 2, horizon: 4, replan_every: 10}
  paper: {dynamics_steps: 5000, classifier_steps: 2000, num_candidates: 200, num_elites: 20}
dynamics_steps: ${oc.select:method.preset_sizes.${preset.name}.dynamics_steps,1500}
classifier_steps: ${oc.select:method.preset_sizes.${preset.name}.classifier_steps,800}
batch_size: ${oc.select:method.preset_sizes.${preset.name}.batch_size,32}
lr: 1.0e-3
channels: 16
hidden: 64
augment_pad: 2
replan_every: ${oc.select:method.preset_sizes.${preset.name}.replan_every,5}  # pixel MPC is expensive
planner:
  horizon: ${oc.select:method.preset_sizes.${preset.name}.horizon,5}
  num_candidates: ${oc.select:method.preset_sizes.${preset.name}.num_candidates,64}
  num_elites: ${oc.select:method.preset_sizes.${preset.name}.num_elites,8}
  iterations: ${oc.select:method.preset_sizes.${preset.name}.iterations,3}
  init_std: 1.0
  min_std: 0.05
  reward_on: last   # last | all
eval:
  trials: ${oc.select:method.preset_sizes.${preset.name}.eval_trials,${oc.select:algorithm.eval.trials,null}}

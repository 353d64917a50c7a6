# Pixel-space ablation (deep visual foresight): action-conditioned next-frame predictor on
# random robot data, per-stage pixel classifiers from translated instruction frames, CEM in
# pixel space, evaluated by AVID's own stage machine (algorithm.alpha, K, attempt_steps,
# eval.max_tries). Not trained online (as in the paper). Table I: stage-aware, human obs.
name: pixel_space
_target_: avid_rl.methods.pixel_space.PixelSpaceRunner
assumptions: {stage_aware: true, human_obs: true, robot_obs: false, robot_actions: false}
dynamics_steps: ${sizes.pixel_space.dynamics_steps}
classifier_steps: ${sizes.pixel_space.classifier_steps}
batch_size: ${sizes.pixel_space.batch_size}
lr: 1.0e-3
channels: 16
hidden: 64
augment_pad: 2
replan_every: ${sizes.pixel_space.replan_every}  # pixel MPC is expensive
planner:
  horizon: ${sizes.pixel_space.horizon}
  num_candidates: ${sizes.pixel_space.num_candidates}
  num_elites: ${sizes.pixel_space.num_elites}
  iterations: ${sizes.pixel_space.iterations}
  init_std: 1.0
  min_std: 0.05
  reward_on: last   # last | all
eval:
  trials: ${sizes.pixel_space.eval_trials}

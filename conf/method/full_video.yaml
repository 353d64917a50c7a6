# Full-video ablation: BCO on the *translated* human demos (the whole video, not just the
# instruction images). Table I: human obs, not stage-aware.
name: full_video
_target_: avid_rl.methods.full_video.FullVideoRunner
assumptions: {stage_aware: false, human_obs: true, robot_obs: false, robot_actions: false}
inverse_steps: ${sizes.full_video.inverse_steps}
policy_steps: ${sizes.full_video.policy_steps}
batch_size: ${sizes.full_video.batch_size}
lr: 1.0e-3
loss: mse
channels: 16
hidden: 64
augment_pad: 2
online_iterations: ${sizes.full_video.online_iterations}
online_episodes: ${sizes.full_video.online_episodes}
online_steps: null
online_noise: 0.1
eval:
  trials: ${sizes.full_video.eval_trials}
  max_steps: ${sizes.full_video.eval_steps}

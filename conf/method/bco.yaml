# BCO (Torabi et al. 2018) from robot demo *observations*: inverse model p(a|o,o') on
# random robot data labels the demos, then BC. online_iterations > 0 gives BCO(alpha)
# (policy rollouts added to the inverse model's data; those are Table I's online images).
name: bco
_target_: avid_rl.methods.bco.BCORunner
assumptions: {stage_aware: false, human_obs: false, robot_obs: true, robot_actions: false}
inverse_steps: ${sizes.bco.inverse_steps}
policy_steps: ${sizes.bco.policy_steps}
batch_size: ${sizes.bco.batch_size}
lr: 1.0e-3
loss: mse
channels: 16
hidden: 64
augment_pad: 2
online_iterations: ${sizes.bco.online_iterations}
online_episodes: ${sizes.bco.online_episodes}
online_steps: null   # rollout length; null: task.demo_steps
online_noise: 0.1    # exploration noise on the cloned policy's actions
eval:
  trials: ${sizes.bco.eval_trials}
  max_steps: ${sizes.bco.eval_steps}

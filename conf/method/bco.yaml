# BCO (Torabi et al. 2018) from robot demo *observations*: inverse model p(a|o,o') on
# random robot data labels the demos, then BC. online_iterations > 0 gives BCO(alpha)
# (policy rollouts added to the inverse model's data; those are Table I's online images).
name: bco
_target_: avid_rl.methods.bco.BCORunner
assumptions: {stage_aware: false, human_obs: false, robot_obs: true, robot_actions: false}
preset_sizes:
  smoke: {inverse_steps: 3, policy_steps: 3, batch_size: 8, online_iterations: 0,
          eval_trials: 2, eval_steps: 8}
  quick: {inverse_steps: 800, policy_steps: 800, batch_size: 32, online_iterations: 1,
          online_episodes: 3}
  paper: {inverse_steps: 5000, policy_steps: 5000, online_iterations: 2, online_episodes: 10}
inverse_steps: ${oc.select:method.preset_sizes.${preset.name}.inverse_steps,1500}
policy_steps: ${oc.select:method.preset_sizes.${preset.name}.policy_steps,1500}
batch_size: ${oc.select:method.preset_sizes.${preset.name}.batch_size,64}
lr: 1.0e-3
loss: mse
channels: 16
hidden: 64
augment_pad: 2
online_iterations: ${oc.select:method.preset_sizes.${preset.name}.online_iterations,0}
online_episodes: ${oc.select:method.preset_sizes.${preset.name}.online_episodes,5}
online_steps: null   # rollout length; null: task.demo_steps
online_noise: 0.1    # exploration noise on the cloned policy's actions
eval:
  trials: ${oc.select:method.preset_sizes.${preset.name}.eval_trials,${oc.select:algorithm.eval.trials,null}}
  max_steps: ${oc.select:method.preset_sizes.${preset.name}.eval_steps,null}

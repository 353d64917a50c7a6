# Single-view TCN: triplet-loss embedding on human demo videos + random robot videos;
# reward -||phi(time-aligned demo frame) - phi(decoded predicted frame)|| with AVID's RL
# subroutine (world model + latent CEM). Table I: human obs, not stage-aware.
name: tcn
_target_: avid_rl.methods.tcn.TCNRunner
assumptions: {stage_aware: false, human_obs: true, robot_obs: false, robot_actions: false}
preset_sizes:
  smoke: {tcn_steps: 3, batch_size: 8, wm_steps: 3, wm_batch: 4, wm_seq: 4, latent_dim: 8,
          wm_channels: 8, horizon: 2, num_candidates: 8, num_elites: 2, iterations: 1,
          online_iterations: 0, eval_trials: 2, eval_steps: 8, neg_gap: 3}
  quick: {tcn_steps: 500, wm_steps: 1500, online_iterations: 0, num_candidates: 32,
          num_elites: 4, iterations: 2, horizon: 5}
  paper: {tcn_steps: 3000, wm_steps: 5000, online_iterations: 3, online_episodes: 10,
          num_candidates: 500, num_elites: 50}
embed_dim: 32
channels: 16
tcn_steps: ${oc.select:method.preset_sizes.${preset.name}.tcn_steps,1000}
batch_size: ${oc.select:method.preset_sizes.${preset.name}.batch_size,32}
lr: 3.0e-4
margin: 0.2
pos_window: 2     # positives within this many frames of the anchor
neg_gap: ${oc.select:method.preset_sizes.${preset.name}.neg_gap,8}  # negatives this far
augment_pad: 2
world_model:      # WorldModel constructor arguments (image_size/action_dim come from data)
  latent_dim: ${oc.select:method.preset_sizes.${preset.name}.latent_dim,32}
  channels: ${oc.select:method.preset_sizes.${preset.name}.wm_channels,32}
world_model_train:  # avid_rl.world_model.train.train_world_model keys
  steps: ${oc.select:method.preset_sizes.${preset.name}.wm_steps,1500}
  batch_size: ${oc.select:method.preset_sizes.${preset.name}.wm_batch,16}
  seq_len: ${oc.select:method.preset_sizes.${preset.name}.wm_seq,8}
  prediction_k: ${oc.select:method.preset_sizes.${preset.name}.wm_seq,8}
  num_pictures: 2
# LatentCEM sizes. Through the pipeline these go on top of AVID's cfg.planner (same class
# and settings): every candidate step is decoded and embedded, so TCN needs fewer.
planner:
  horizon: ${oc.select:method.preset_sizes.${preset.name}.horizon,8}
  num_candidates: ${oc.select:method.preset_sizes.${preset.name}.num_candidates,100}
  num_elites: ${oc.select:method.preset_sizes.${preset.name}.num_elites,10}
  iterations: ${oc.select:method.preset_sizes.${preset.name}.iterations,3}
  reward_on: all
online_iterations: ${oc.select:method.preset_sizes.${preset.name}.online_iterations,0}
online_episodes: ${oc.select:method.preset_sizes.${preset.name}.online_episodes,5}
online_train_steps: 200
# use AVID's own world model (pipeline cache) and planner (cfg.planner) when run by the
# pipeline; false (or a direct runner.run) trains the world model below with `planner` here
shared_rl: true
eval:
  trials: ${oc.select:method.preset_sizes.${preset.name}.eval_trials,${oc.select:algorithm.eval.trials,null}}
  max_steps: ${oc.select:method.preset_sizes.${preset.name}.eval_steps,null}

# Single-view TCN: triplet-loss embedding on human demo videos + random robot videos;
# reward -||phi(time-aligned demo frame) - phi(decoded predicted frame)|| with AVID's RL
# subroutine (world model + latent CEM). Table I: human obs, not stage-aware.
name: tcn
_target_: avid_rl.methods.tcn.TCNRunner
assumptions: {stage_aware: false, human_obs: true, robot_obs: false, robot_actions: false}
embed_dim: 32
channels: 16
tcn_steps: ${sizes.tcn.tcn_steps}
batch_size: ${sizes.tcn.batch_size}
lr: 3.0e-4
margin: 0.2
pos_window: 2     # positives within this many frames of the anchor
neg_gap: ${sizes.tcn.neg_gap}  # negatives this far
augment_pad: 2
world_model:      # WorldModel constructor arguments (image_size/action_dim come from data)
  latent_dim: ${sizes.tcn.latent_dim}
  channels: ${sizes.tcn.wm_channels}
world_model_train:  # avid_rl.world_model.train.train_world_model keys
  steps: ${sizes.tcn.wm_steps}
  batch_size: ${sizes.tcn.wm_batch}
  seq_len: ${sizes.tcn.wm_seq}
  prediction_k: ${sizes.tcn.wm_seq}
  num_pictures: 2
# LatentCEM sizes. Through the pipeline these go on top of AVID's cfg.planner (same class
# and settings); with amortize_steps > 0 they default to AVID's own search sizes.
planner:
  horizon: ${sizes.tcn.horizon}
  num_candidates: ${sizes.tcn.num_candidates}
  num_elites: ${sizes.tcn.num_elites}
  iterations: ${sizes.tcn.iterations}
  reward_on: all
# psi(z) ~ phi(decode(z)) (avid_rl.methods.tcn.AmortizedEmbedding) fitted on the latents of
# this many random robot frames and of predictions from them: the reward then costs an MLP per
# candidate step, not a decode + conv (benchmarks/bench_methods.py); 0 = the paper's definition
amortize_steps: ${sizes.tcn.amortize_steps}
amortize_frames: ${sizes.tcn.amortize_frames}
online_iterations: ${sizes.tcn.online_iterations}
online_episodes: ${sizes.tcn.online_episodes}
online_train_steps: 200
# use AVID's own world model (pipeline cache) and planner (cfg.planner) when run by the
# pipeline; false (or a direct runner.run) trains the world model below with `planner` here
shared_rl: true
eval:
  trials: ${sizes.tcn.eval_trials}
  max_steps: ${sizes.tcn.eval_steps}

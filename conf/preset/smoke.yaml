# @package _global_
# Every phase with tiny data and networks: for the tests (a few minutes on 2 CPU cores).
preset:
  name: smoke
data:
  human_demos: {episodes: 2}
  human_random: {episodes: 1, steps: 10}
  robot_random: {episodes: 6, steps: 10, setting_changes: 1}
  robot_demos: {episodes: 2}
translator:
  train: {epochs: 1, decay_start: 1, steps_per_epoch: 4, batch_size: 4, sample_count: 2}
world_model:
  build: {latent_dim: 8, channels: 8, dynamics_hidden: [32, 32]}
  train: {steps: 20, batch_size: 4, seq_len: 4, prediction_k: 3, image_every: 1000,
          checkpoint_every: 1000, num_pictures: 2}
classifier:
  build: {hidden: [16], steps: 30}
  train: {steps: 30}
search:
  num_candidates: 32
  num_elites: 4
  iterations: 2
  horizon: 3
algorithm:
  attempt_steps: 4
  explore_steps: 2
  explore_queries: 1
  reliable_passes: 1
  progress: false
  retrain: {model_steps: 3, classifier_steps: 10, pool_size: 64}
  budget: {images: 40, passes: 1}
  eval: {trials: 2, videos: 1, max_tries: 1}
diagnose: {trials: 2, videos: 1}
# the comparison methods' sizes (conf/method/*.yaml read sizes.<method>.*)
sizes:
  bc: {train_steps: 3, batch_size: 8, eval_trials: 2, eval_steps: 8}
  bco: {inverse_steps: 3, policy_steps: 3, batch_size: 8, online_iterations: 0, eval_trials: 2, eval_steps: 8}
  full_video: {inverse_steps: 3, policy_steps: 3, batch_size: 8, online_iterations: 0, eval_trials: 2, eval_steps: 8}
  pixel_space: {dynamics_steps: 3, classifier_steps: 3, batch_size: 8, num_candidates: 8, num_elites: 2, iterations: 1, horizon: 2, replan_every: 2, eval_trials: 2}
  tcn: {tcn_steps: 3, batch_size: 8, wm_steps: 3, wm_batch: 4, wm_seq: 4, latent_dim: 8, wm_channels: 8, horizon: 2, num_candidates: 8, num_elites: 2, iterations: 1, online_iterations: 0, eval_trials: 2, eval_steps: 8, neg_gap: 3, amortize_steps: 5, amortize_frames: 32}

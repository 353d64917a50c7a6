# @package _global_
# The default main job: small models, results a person can look at (≤ 30 min on 2 CPU cores).
preset:
  name: quick
data:
  human_demos: {episodes: 10}
  # random data at the paper's size (coffee ~8,100 robot frames; about a minute to collect)
  human_random: {episodes: "${task.budget.human_random_episodes}", steps: 30}
  robot_random: {episodes: "${task.budget.robot_random_episodes}", steps: 30}
  robot_demos: {episodes: 10}
translator:
  train: {epochs: 6, decay_start: 3, steps_per_epoch: 80, batch_size: 8}
world_model:
  train: {steps: 1500, batch_size: 12, seq_len: 8, image_every: 400, checkpoint_every: 200}
search:               # the RL loop re-plans every step: a lighter CEM than the benchmark's
  num_candidates: 300
  num_elites: 30
  iterations: 3
  horizon: 8
algorithm:
  attempt_steps: 20
  explore_steps: 6
  explore_queries: 2
  retrain: {model_steps: 100, classifier_steps: 200, every: 2, pool_size: 1500}
  budget: {images: 800, passes: 3}
  eval: {trials: 10, videos: 3}
# the comparison methods' sizes (conf/method/*.yaml read sizes.<method>.*)
sizes:
  bc: {train_steps: 1000, batch_size: 32}
  bco: {inverse_steps: 800, policy_steps: 800, batch_size: 32, online_iterations: 1, online_episodes: 3}
  full_video: {inverse_steps: 800, policy_steps: 800, batch_size: 32, online_iterations: 1, online_episodes: 3}
  pixel_space: {dynamics_steps: 800, classifier_steps: 400, num_candidates: 32, num_elites: 4, iterations: 2, horizon: 4, replan_every: 10}
  tcn: {tcn_steps: 500, wm_steps: 1500, online_iterations: 0}  # plans with search (amortized reward)

# @package _global_
# Between quick and paper: the paper's data budgets (demos, random data, online images,
# 20 evaluation trials) with models and searches sized to ≤ 90 min per task on 2 CPU cores
# (the paper's own sizes are `preset=paper`; measured in docs/diagnose.md, "The long preset").
preset:
  name: long
data:
  human_demos: {episodes: "${task.budget.human_demos}"}
  human_random: {episodes: "${task.budget.human_random_episodes}", steps: 30}
  robot_random: {episodes: "${task.budget.robot_random_episodes}", steps: 30}
  robot_demos: {episodes: "${task.budget.human_demos}"}
translator:   # 1,500 CycleGAN steps (quick: 480, ~1.2 s each here)
  train: {epochs: 25, decay_start: 12, steps_per_epoch: 60, batch_size: 8}
world_model:  # 4,000 steps (quick: 1,500, ~3 steps/s here)
  train: {steps: 4000, batch_size: 12, seq_len: 8, image_every: 1000, checkpoint_every: 500}
search: {num_candidates: 500, num_elites: 50, iterations: 4, horizon: 10}
algorithm:
  attempt_steps: 30
  retrain: {model_steps: 100, classifier_steps: 300, every: 2, pool_size: 2000}
  budget: {images: "${task.budget.online_images}", passes: 10}
  eval: {trials: 20, videos: 3}
# the comparison methods' sizes (conf/method/*.yaml read sizes.<method>.*)
sizes:
  bc: {train_steps: 3000, batch_size: 32}
  bco: {inverse_steps: 2500, policy_steps: 2500, batch_size: 32, online_iterations: 2, online_episodes: 5}
  full_video: {inverse_steps: 2500, policy_steps: 2500, batch_size: 32, online_iterations: 2, online_episodes: 5}
  pixel_space: {dynamics_steps: 2500, classifier_steps: 1000, num_candidates: 64, num_elites: 8, iterations: 3, horizon: 5, replan_every: 5}
  tcn: {tcn_steps: 1500, wm_steps: 4000, online_iterations: 1, online_episodes: 5}

# @package _global_
# The paper's data budgets (Table I) and hyperparameters (alpha = 0.8, K = 3): hours on a
# CPU, meant for a GPU. Online budget = the paper's online images for the task.
preset:
  name: paper
data:
  human_demos: {episodes: "${task.budget.human_demos}"}
  human_random: {episodes: "${task.budget.human_random_episodes}", steps: 30}
  robot_random: {episodes: "${task.budget.robot_random_episodes}", steps: 30}
  robot_demos: {episodes: "${task.budget.human_demos}"}
translator:
  train: {epochs: 40, decay_start: 20, steps_per_epoch: null, batch_size: 8}
world_model:
  train: {steps: 20000, batch_size: 32, seq_len: 10}
search: {num_candidates: 1000, num_elites: 100, iterations: 5, horizon: 10}
algorithm:
  alpha: 0.8
  K: 3
  attempt_steps: 30
  retrain: {model_steps: 500, classifier_steps: 500, every: 1}
  budget: {images: "${task.budget.online_images}", passes: 20}
  eval: {trials: 10}
# the comparison methods' sizes (conf/method/*.yaml read sizes.<method>.*)
sizes:
  bc: {train_steps: 5000}
  bco: {inverse_steps: 5000, policy_steps: 5000, online_iterations: 2, online_episodes: 10}
  full_video: {inverse_steps: 5000, policy_steps: 5000, online_iterations: 2, online_episodes: 10}
  pixel_space: {dynamics_steps: 5000, classifier_steps: 2000, num_candidates: 200, num_elites: 20}
  tcn: {tcn_steps: 3000, wm_steps: 5000, online_iterations: 3, online_episodes: 10, num_candidates: 500, num_elites: 50}

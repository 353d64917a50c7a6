# @package _global_
# The paper's data budgets (Table I) and hyperparameters (alpha = 0.8, K = 3).
preset:
  name: paper
data:
  human_demos: {episodes: "${task.budget.human_demos}"}
  human_random: {episodes: "${task.budget.human_random_episodes}", steps: 30}
  robot_random: {episodes: "${task.budget.robot_random_episodes}", steps: 30}
  robot_demos: {episodes: "${task.budget.human_demos}"}

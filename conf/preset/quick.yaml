# @package _global_
# The default main job: small models, results a person can look at (≤ 30 min on CPU).
preset:
  name: quick
data:
  human_demos: {episodes: 10}
  human_random: {episodes: 5, steps: 30}
  robot_random: {episodes: 60, steps: 30}
  robot_demos: {episodes: 10}

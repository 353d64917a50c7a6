# @package _global_
# Every phase with tiny data and networks: for the tests (minutes on 2 CPU cores).
preset:
  name: smoke
data:
  human_demos: {episodes: 2}
  human_random: {episodes: 1, steps: 10}
  robot_random: {episodes: 4, steps: 10, setting_changes: 1}
  robot_demos: {episodes: 2}

# The coffee scene with two stages that need no grasp: the open fingers around the cup,
# then above the button (avid_rl.sim.tasks.ReachTask); docs/diagnose.md.
name: reach
num_stages: 2
sim: {}
demo_steps: 60
# Budgets sized like coffee's per stage (the paper has no such task)
budget:
  human_demos: 20
  human_random_images: 500
  human_random_episodes: 16
  pretraining_images: 8600
  robot_random_episodes: 261
  setting_changes: 6
  online_images: 2000
  key_presses: 90

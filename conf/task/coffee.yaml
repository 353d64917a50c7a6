name: coffee
num_stages: 3
# keyword arguments of the composer task (avid_rl.sim.tasks.CoffeeTask)
sim:
  # stage 3: "above_button" (paper: gripper within 5 cm above the button) or "pressed"
  final_stage: above_button
# most actions a scripted demo may take (demos stop at the last stage)
demo_steps: 120
# The paper's data budgets for this task (Table I; §V-B)
budget:
  human_demos: 30          # 900 demo images
  human_random_images: 500
  human_random_episodes: 16   # x 31 frames ~ 500 images
  pretraining_images: 8600 # random human + random robot
  robot_random_episodes: 261  # x 31 frames ~ 8100 = 8600 - 500
  setting_changes: 6
  online_images: 3015
  key_presses: 131

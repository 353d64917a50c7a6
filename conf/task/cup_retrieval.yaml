name: cup_retrieval
num_stages: 5
# keyword arguments of the composer task (avid_rl.sim.tasks.CupRetrievalTask)
sim:
  drawer_open_distance: 0.12  # metres the drawer must be open for stage 2
  # stage 1: both finger pads on the handle bar (contact: closed fingers pressed on the bar
  # from one side, a hook, count) or also the bar between the pads (between)
  handle_grasp: contact
demo_steps: 200
budget:
  human_demos: 20          # 600 demo images
  human_random_images: 300
  human_random_episodes: 10   # x 31 frames ~ 300 images
  pretraining_images: 7500
  robot_random_episodes: 232  # x 31 frames ~ 7200 = 7500 - 300
  setting_changes: 11
  online_images: 1740
  key_presses: 126

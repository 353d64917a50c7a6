# AVID (ours): CycleGAN-translated instruction images, latent classifiers, stage-wise
# latent MPC-CEM with learned resets and success queries (Algorithm 1).
name: avid
assumptions: {stage_aware: true, human_obs: true, robot_obs: false, robot_actions: false}

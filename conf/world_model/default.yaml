# The structured latent variable model of AVID §III-B and its training.
# Override e.g. `world_model.build.latent_dim=64 world_model.train.steps=5000`.
build:
  _target_: avid_rl.world_model.WorldModel
  latent_dim: 32
  action_dim: 4
  image_size: ${env.image_size}
  channels: 32                 # conv width of the first layer (doubles per layer, up to 8x)
  encoder: conv                # conv (4×4 grid, linear head) | spatial_softmax (feature points)
  keypoints: 32                # spatial_softmax only: feature points (x, y each)
  coord_channels: false        # conv only: x, y coordinate input channels (CoordConv)
  inverse_head: false          # an a_t <- (s_t, s_{t+1}) head, for train.inverse_dynamics
  proprio_dim: 0               # a head s_t -> the robot's own sensor readings, for train.proprio
                               # (4 for the default proprio_keys: tcp xyz + finger closure)
  proprio_head: mlp            # mlp (s_t -> readings) | latent (the readings are s_t's first
                               # proprio_dim coordinates; measured: docs/diagnose.md)
  dynamics_hidden: [256, 256]  # mu(s, a) and Sigma(s, a) MLPs
  dynamics_activation: relu    # relu | elu | silu (relu is cheapest in the planner's loop)
  residual_dynamics: true      # mu(s, a) = s + f(s, a)
  ensemble: 0                  # extra mean-dynamics heads, each fitted by the refit from its own
                               # initialisation on a bootstrap of the windows (needs
                               # train.refit_steps > 0; for planner.ensemble_pessimism)
  min_std: 0.001
train:
  steps: 2000
  batch_size: 16               # sequences per step
  seq_len: 8                   # frames per sequence (SliceSampler slices within episodes)
  lr: 6.0e-4
  weight_decay: 0.0
  grad_clip: 100.0
  obs_std: 0.1                 # std of the Gaussian p(o | s) on pixels in [0, 1]
  free_nats: 0.0               # 0 = the paper's ELBO exactly
  kl_balance: null             # null = off; e.g. 0.8 for Dreamer-v2 KL balancing
  kl_scale: 1.0
  overshoot: 0.0               # weight of the open-loop mean-dynamics error (0 = the paper's
                               # ELBO; measured: benchmarks/bench_square_lab.py, docs/diagnose.md)
  inverse_dynamics: 0.0        # weight of the inverse head's action error (0 = the paper's
                               # ELBO; > 0 needs build.inverse_head=true)
  proprio: 0.0                 # weight of the proprio head's error (0 = the paper's ELBO; > 0
                               # needs build.proprio_dim; measured: docs/diagnose.md)
  proprio_keys: [ee_pos, grip] # the robot's own sensors only (avid_rl.keys.PROPRIO)
  refit_steps: 0               # after the ELBO, fit the mean dynamics alone to roll the frozen
                               # encoder's means open loop (0 = the paper's ELBO alone; Algorithm
                               # 1's retraining refits in proportion; measured: docs/diagnose.md)
  refit_horizon: 8             # ... over windows of this many steps
  refit_batch_size: 128        # ... windows per step
  refit_lr: 6.0e-4
  foreground_weight: 0.0       # extra weight of pixels unlike the data's median frame (0 = the
                               # paper's ELBO; measured: docs/diagnose.md)
  log_every: 10
  checkpoint_every: 200
  image_every: 500
  prediction_k: 8              # open-loop steps in the prediction strips
  num_pictures: 4
  pictures: true               # write reconstruction / prediction-strip PNGs
  seed: ${seed}
  resume: true
  device: ${device}

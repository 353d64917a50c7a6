# CycleGAN human->robot translator (paper §III-A), sized for 64x64 on a CPU.
# Default network: ngf=ndf=32, 3 residual blocks, batch 8, bf16 autocast where native:
# ~10-16 image pairs/s on the 2-core lab CPU vs ~1.4 for the CycleGAN paper's size
# (ngf=ndf=64, 6 blocks, batch 1); see benchmarks/bench_cyclegan.py and docs/translation.md.
name: cyclegan
# A trained translator (checkpoint.pt or the out_dir of train_cyclegan); null: untrained net.
checkpoint: null
build:
  _target_: avid_rl.translation.networks.CycleGAN
  ngf: 32
  ndf: 32
  n_blocks: 3
  n_layers_d: 3
  n_downsampling: 2
  norm: instance
  image_size: ${oc.select:env.image_size,64}
train:
  epochs: 20
  decay_start: 10          # constant LR for this many epochs, then linear decay to 0
  steps_per_epoch: 100     # null: one pass over the larger domain per epoch
  batch_size: 8
  lr: 2.0e-4
  betas: [0.5, 0.999]
  lambda_cycle: 10.0
  lambda_identity: 0.5     # identity weight = lambda_identity * lambda_cycle
  pool_size: 50
  augmentation:
    shift: 4               # replicate-pad by 4 px, random 64x64 crop
    brightness: 0.05
    contrast: 0.05
    hflip: false           # mirroring would swap the scene's left and right
  channels_last: true
  bf16: auto               # true | false | auto (native bf16 only, e.g. AMX / Ampere+)
  seed: ${oc.select:seed,0}
  log_every: 10
  sample_count: 8

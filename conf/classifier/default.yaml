# Per-stage success classifiers C_0..C_S on latents (AVID §III-C).
build:
  _target_: avid_rl.world_model.StageClassifiers
  num_stages: ${task.num_stages}
  latent_dim: ${world_model.build.latent_dim}
  head: mlp                    # mlp | quadratic (b - |A(z - c)|^2: log C a learned distance
                               # to the goal, docs/diagnose.md)
  hidden: [64]                 # mlp only; [] = logistic heads
  metric_rank: null            # quadratic only: rows of A (null = latent_dim)
  lr: 1.0e-3
  weight_decay: 1.0e-4
  batch_size: 256              # half positives, half negatives (class-balanced)
  steps: 500                   # default steps per fit()
  noise_std: 0.0               # Gaussian latent noise as augmentation
  # The other stages' positives as C_i's negatives: true (all: the paper's instruction
  # images, plus any soft approach frames), false (none), or hard (only those labelled 1;
  # stage i+1's approach frames show stage i done, gripping the handle while the drawer
  # comes out). docs/diagnose.md.
  other_positives_as_negatives: true
  # Negatives per minibatch: draw this many times as many and keep the ones C scores
  # highest (online hard-negative mining; 1 = the paper's uniform draw). docs/diagnose.md.
  hard_negatives: 1
  # This share of each minibatch's negatives from the labelled ones (the robot's false
  # successes and EXPLORE "no"s) once there are any; 0 = uniform over all negatives, where
  # a few key presses drown in thousands of background frames. docs/diagnose.md.
  labelled_negative_share: 0.0
  # A second head per stage trained on the hard positives only (instruction, hold and
  # confirmed goal images) answers C > alpha (queries, stops); the soft-labelled head stays
  # the planner's reward. false = one head for both (the paper). docs/diagnose.md.
  success_heads: false
  # With success heads, the planner's reward log C reads: soft (the soft-labelled head, as
  # before), success (the success head) or both (the sum of the two log C). At a handle the
  # soft head prefers the open fingers beside it to the grasp. docs/diagnose.md.
  reward: soft
  # The expected share of stage successes among the robot's unlabelled frames (the random
  # data and the loop's unanswered frames): > 0 treats them as unlabelled, not negatives
  # (non-negative PU learning, Kiryo et al. 2017), since random data with the cup in the
  # gripper holds stage 1 done; a number, or one per C_0..C_S. 0 = the paper (all negatives).
  # Needs hard_negatives: 1. docs/diagnose.md.
  unlabelled_prior: 0.0
  # Shift every training image by up to this many pixels at each fit (replicate-padded
  # random crops, DrQ's augmentation), so that ten instruction images teach C_i more than
  # a bump at each one's exact pixels; 0 = the paper (no augmentation). docs/diagnose.md.
  image_shift: 0
  # ... and draw each positive this many times (each with its own shift); every other
  # image is drawn once. Needs image_shift > 0.
  positive_copies: 1
  seed: ${seed}
train:
  steps: 500                   # steps per (re)fit in the stage-wise trainer
  threshold: 0.5               # decision threshold for accuracy / precision-recall reports
  # Translated demo frames before each stage boundary (this many steps before it) as
  # negatives for C_i, so C_i cannot tell "translated" from "real" instead of "done" from
  # "not done"; null = only the paper's negatives (robot images). docs/diagnose.md.
  demo_negatives: null
  # The translated demo frames this many steps before each instruction frame as extra
  # positives for C_i, widening its slope along the approach; 0 = the paper (instruction
  # frames only). docs/diagnose.md.
  approach_positives: 0
  # Their soft labels: the frame k steps before the instruction frame is labelled decay**k,
  # so log C_i is taught a time-to-goal along the approach; 1.0 = hard positives.
  approach_decay: 1.0
  # ... times this: the frame k steps before is labelled scale * decay**k, so the step up
  # to the goal itself (label 1) is set apart from the slope (at a handle the open fingers
  # just before the grasp are not done); 1.0 = decay**k alone. docs/diagnose.md.
  approach_scale: 1.0
  # The translated demo frames up to this many steps after each instruction frame (before
  # the next stage's mark) as extra hard positives for C_i: the stage is done on them too,
  # and ten instruction frames alone leave C_i a narrow bump each; 0 = the paper.
  # docs/diagnose.md.
  hold_positives: 0

# Algorithm 1 (stage-wise latent MPC with learned resets and feedback), paper values.
_target_: avid_rl.learning.stagewise.algorithm_config
alpha: 0.8                 # classifier threshold: query the oracle when C_stage > alpha
ask_above: null            # a forward attempt in the loop stops and asks once C_stage > this
                           # (null = alpha, the paper); resets and evaluation keep alpha
K: 3                       # consecutive threshold misses before retraining and starting over
attempt_steps: 30          # MPC steps per forward attempt
reset_steps: null          # MPC steps per reset (null = attempt_steps)
stop_on_threshold: true    # end an attempt as soon as C_stage > alpha
stop_at: first             # ... on that frame, or `peak`: on the first later frame where C
                           # falls (measured: docs/diagnose.md, "Where the evaluation stops"),
                           # or `twice`: on the second frame in a row above alpha; or a
                           # list, one rule per stage ([first,twice,first,first,first])
explore_steps: 10          # EXPLORE: random moves after a "no"
explore_queries: 3         # ... and this many oracle queries spread over them
explore_scale: 0.5         # random action magnitude
explore_negatives: true    # EXPLORE frames answered "no" become negatives too
advance_on_explore_yes: false  # an EXPLORE "yes" moves on to the next stage from there
                           # (false = the paper: label it, then reset), docs/diagnose.md
explore_hold_grip: false   # one random gripper command for the whole EXPLORE segment
                           # (false = a new one every step, the paper's "moves randomly")
reset_after_failure: true  # after a "no", reset with C_{stage-1} (paper §IV-B text)
reverse: true              # after the last stage, run the algorithm in reverse to stage 0
hindsight_positives: 0     # after a "yes", the robot's k-th frame before it becomes a soft
hindsight_decay: 0.7       # positive decay**k for that stage (0 = the paper), diagnose.md
query_peak_above: null     # after an attempt that never passed alpha, ask about its highest-C
                           # frame when C > this (a replayed image; null = never, the paper)
advance_on_peak_yes: false # after a "yes" at the peak, ask about the current frame too:
                           # a "yes" there moves on to the next stage (needs query_peak_above)
reliable_passes: 2         # stop after this many consecutive clean forward passes
seed: ${seed}
progress: true
retrain:
  model_steps: 200         # world-model gradient steps per retraining
  classifier_steps: 200    # classifier steps per retraining
  every: 1                 # retrain on every n-th trigger (a "no" or K misses)
  pool_size: 2000          # frames encoded as the classifiers' negatives pool
  pool_source: all         # all: D + every online frame | pretraining: D only (online
                           # frames count as negatives only once labelled), docs/diagnose.md
  classifier_restart: false  # draw the heads afresh at each retraining (false: fine-tune,
                             # steps add up over the run), docs/diagnose.md
budget:                    # stop at the first one spent; null = unlimited
  images: 3000             # online images (paper: 3015 coffee, 1740 cup retrieval)
  wall_time_s: null
  passes: 10
eval:
  trials: 10               # paper: 10 trials per method and task
  seed: 10000              # new seeds, disjoint from training
  videos: 3
  max_tries: null          # forward tries per stage at evaluation (null = K)
  video_format: gif        # gif | mp4
  fps: 10
  out: null                # job=evaluate only: its folder (null = <run>/eval, rewriting the
                           # run's report and results.json; set: the run's stay as they are)
  planner:                 # the planner at evaluation (the run's own and job=evaluate):
    action_repeat: null    # null = as in training (planner.*); any other planner setting
    horizon: null          # with ++algorithm.eval.planner.<key>=<value>. Cup retrieval,
    num_candidates: null   # trained at 1, evaluated at action_repeat 2: stage 1 65 -> 82 of
    iterations: null       # 420 over seven seeds, behind on three (docs/diagnose.md)
  task_sim: {}             # job=evaluate with out only: task.sim keys for the evaluation's lab
                           # alone, e.g. {handle_grasp: between} (the run's phases keep task.sim)

# Our latent CEM (fast, batched over envs x candidates). The model and the reward come at
# runtime: instantiate(cfg.planner)(model=model, reward_fn=reward_fn).
_target_: avid_rl.planners.LatentCEM
_partial_: true
action_dim: 4
horizon: ${search.horizon}
num_candidates: ${search.num_candidates}
num_elites: ${search.num_elites}
iterations: ${search.iterations}
init_std: 1.0
min_std: 0.05
warm_start: true
reward_on: all                 # all | last
action_repeat: 1
keep_mean: true
action_cost: 0.0               # score -= cost * sum of squared actions: hold still where the
                               # reward is flat (at a goal); docs/diagnose.md
grip_hold: 0.0                 # > 0: the executed grip keeps its last sign unless the plan
                               # asks for the other by at least this much (docs/diagnose.md)
grip_hold_start: plan          # plan | fingers: a trial's first grip is held against the
                               # fingers' own reading (a cup in the gripper stays shut)
uncertainty_cost: 0.0          # > 0: score -= cost * sum over imagined steps of the mean log
                               # std of the model's dynamics (docs/diagnose.md)
ensemble_pessimism: null       # a number β >= 0: roll every candidate out under each head of
                               # the model's ensemble (world_model.build.ensemble), score the
                               # heads' mean return - β * their std (docs/diagnose.md)
reward_exp: false              # true: score the sum of exp(reward), C rather than the paper's
                               # log C, so far from the goal C's guesses weigh ~0 (diagnose.md)
noise_beta: 0.0                # candidates' noise ~ 1/f^beta over the horizon: 0 = white (the
                               # paper's CEM), 2-3 = smooth, iCEM's colored noise (diagnose.md)
action_low: -1.0
action_high: 1.0
fused: true
matmul_dtype: auto             # bf16 dynamics MLP where the hardware has it, else float32
compile: false
seed: ${seed}

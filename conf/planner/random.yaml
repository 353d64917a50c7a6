# Uniform random actions (no planning); model and reward_fn are accepted and ignored.
_target_: avid_rl.planners.RandomPlanner
_partial_: true
action_dim: 4
horizon: 1
action_low: -1.0
action_high: 1.0
seed: ${seed}

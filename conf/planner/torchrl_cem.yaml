# TorchRL's own CEMPlanner over a ModelBasedEnvBase (the reference; slower).
_target_: avid_rl.planners.TorchRLCEM
_partial_: true
action_dim: 4
horizon: 10
num_candidates: 1000
num_elites: 100
iterations: 5

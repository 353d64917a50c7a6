# TorchRL's own CEMPlanner over a ModelBasedEnvBase (the reference; slower).
_target_: avid_rl.planners.TorchRLCEM
_partial_: true
action_dim: 4
horizon: ${search.horizon}
num_candidates: ${search.num_candidates}
num_elites: ${search.num_elites}
iterations: ${search.iterations}

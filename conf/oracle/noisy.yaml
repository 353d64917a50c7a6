# The sim oracle answering wrongly with probability p (a careless supervisor), seeded.
_target_: avid_rl.learning.oracles.NoisyOracle
p: 0.1
seed: ${seed}
stage0_predicate: false

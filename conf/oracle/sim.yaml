# Ground-truth stage predicates from privileged simulator state: a perfect supervisor.
_target_: avid_rl.learning.oracles.SimOracle
# true if the env's predicates vector has S+1 entries (entry 0 = "initial state")
stage0_predicate: false

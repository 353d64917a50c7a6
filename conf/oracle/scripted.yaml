# Replays the answers of a saved query log (queries.jsonl of an earlier run), for exact
# reruns. Errors if the log runs out or a query does not match the recorded one.
_target_: avid_rl.learning.oracles.ScriptedOracle
log: ???                     # e.g. oracle.log=outputs/runs/coffee/quick/avid/seed0/train/queries.jsonl
check_attempt: true
stage0_predicate: false

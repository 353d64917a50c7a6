# Perfect translation (upper bound only a simulator allows): the robot rendered in each
# human frame's state. Needs frames recorded with a `paired_state` entry
# (avid_rl.translation.paired_state(human_env) per frame, i.e. avid_rl.sim.paired's
# robot_state_from_human); renders with avid_rl.sim.paired.apply_robot_state.
name: oracle
build:
  _target_: avid_rl.translation.translators.OracleTranslator
  task: ${oc.select:task.name,coffee}
  image_size: ${oc.select:env.image_size,64}
  setting: default
  # the robot's own camera and lab settings (task.sim: camera probes, cup spread; shadows),
  # so that a translated image looks like what the robot sees
  sim: ${oc.select:task.sim,null}
  shadows: ${oc.select:env.shadows,false}

# Perfect translation (upper bound only a simulator allows): the robot rendered in each
# human frame's privileged state via avid_rl.sim.paired.render_paired.
name: oracle
build:
  _target_: avid_rl.translation.translators.OracleTranslator
  task: ${oc.select:task.name,coffee}
  image_size: ${oc.select:env.image_size,64}

# A real person at a terminal answers each success query with y/n (the paper's key press).
# Each queried frame is saved as a PNG (path printed) and previewed in the terminal.
# Needs an interactive TTY on stdin; errors out immediately otherwise.
_target_: avid_rl.learning.oracles.KeyboardOracle
frames_dir: queries          # relative to the working directory; the main job sets it per run
preview: ansi                # ansi (24-bit colour) | ascii | none
preview_width: 32
single_key: true             # read one key (no Enter); false: read a line (y/yes/n/no)
stage_names: null            # e.g. [initial, cup picked up, cup in machine, above button]
stage0_predicate: false

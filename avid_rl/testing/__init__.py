"""Stand-ins for tests, docs examples and benchmarks: nothing in the package imports them.

- :mod:`avid_rl.testing.toy`: a 1-D multi-stage world with kernel classifiers, a point
  model and a line-search planner that satisfy the stage machine's protocols;
- :mod:`avid_rl.testing.paired_scenes`: synthetic paired human/robot images (no simulator);
- :mod:`avid_rl.testing.moving_square`: a moving-square pixel dataset for the world model;
- :mod:`avid_rl.testing.point_lab`: AVID's whole loop, with its real parts, on the point
  world rendered as pixels (the learning test).
"""

from avid_rl.testing.moving_square import moving_square_dataset
from avid_rl.testing.paired_scenes import paired_scenes
from avid_rl.testing.toy import KernelClassifiers, LineSearchPlanner, PointModel, make_toy

__all__ = ["KernelClassifiers", "LineSearchPlanner", "PointModel", "make_toy",
           "moving_square_dataset", "paired_scenes"]

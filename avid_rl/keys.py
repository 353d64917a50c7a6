"""TensorDict keys: the one contract between avid_rl components.

Every producer and consumer imports its key names from here. ``docs/keys.md``
explains each one. Entries under ``STATE`` are privileged simulator state, read only
by oracles and evaluation, never by learned components.
"""

PIXELS = "pixels"  # uint8 [..., H, W, 3], the camera image
ACTION = "action"  # float32 [..., 4]: (dx, dy, dz, grip) in [-1, 1]
LATENT = "latent"  # float32 [..., D], encoder mean (or sample) of PIXELS
REWARD = "reward"  # float32 [..., 1]
# int64 [..., 1]: the stage the acting policy works towards; ClassifierReward scores the
# next frame with log C_goal_stage (set by the stage machine on each step it takes)
GOAL_STAGE = "goal_stage"
STAGE = "stage"  # int64 [..., 1]: highest stage reached so far (0 = none)
STATE = "state"  # sub-tensordict of privileged simulator state
# The robot's own sensor readings among the STATE entries: the tcp position (forward
# kinematics of the joint encoders) and the finger closure (the gripper's encoder). A real
# Sawyer reports both; neither says where any object is. They are the only STATE entries a
# learned component may read, and only as training targets of the world model's
# ``proprio`` head (never as an input, never in a reward).
PROPRIO = ("ee_pos", "grip")
PREDICATES = ("state", "predicates")  # bool [..., S]: stage i's predicate holds now
DONE = "done"
TERMINATED = "terminated"
TRUNCATED = "truncated"

# Stored-dataset frame keys (flat frames [N]; see avid_rl.data.storage)
EPISODE = "episode"  # int64 [N]: trajectory id (TorchRL SliceSampler traj_key)
STEP = "step"  # int64 [N]: time step inside its episode
# what a world model trains on: these frame keys, plus (STATE, name) for name in PROPRIO
# where the frames carry them (see model_columns)
MODEL_KEYS = (PIXELS, ACTION, EPISODE, STEP)
INSTRUCTION = (
    "instruction"  # int64 [N]: stage i if this frame is stage i's instruction frame, else -1
)
# human frames recorded in the sim: the robot state that re-renders them (the oracle translator)
PAIRED_STATE = "paired_state"


def model_columns(*frames) -> list:
    """The keys a world model (re)trains on in every one of ``frames`` (TensorDicts):
    ``MODEL_KEYS``, plus the robot's own readings ``(STATE, name)`` for ``PROPRIO`` where
    every non-empty one has them. The rest of the state never goes to a model."""
    parts = [f for f in frames if f is not None and f.shape[0]]
    sensors = [(STATE, name) for name in PROPRIO]
    have = bool(parts) and all(k in f.keys(True) for f in parts for k in sensors)
    return [*MODEL_KEYS, *(sensors if have else [])]

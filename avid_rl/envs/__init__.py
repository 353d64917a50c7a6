"""TorchRL environments over the simulated lab."""

from avid_rl.envs.avid_env import AvidEnv, make_env

__all__ = ["AvidEnv", "make_env"]

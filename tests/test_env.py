"""AvidEnv contracts: TorchRL specs, reproducibility, batched envs, transforms, bad input."""

from __future__ import annotations

import functools

import pytest
import torch
from torchrl.envs import ParallelEnv, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from avid_rl import keys
from avid_rl.envs import AvidEnv

PAIRS = [(t, e) for t in ("coffee", "cup_retrieval") for e in ("robot", "human")]


@pytest.mark.parametrize("task,embodiment", PAIRS)
def test_check_env_specs(task: str, embodiment: str) -> None:
    env = AvidEnv(task, embodiment, seed=0, max_steps=5)
    check_env_specs(env, seed=0)
    td = env.rollout(3)
    assert td[keys.PIXELS].dtype == torch.uint8
    assert td[keys.PIXELS].shape == (3, 64, 64, 3)
    assert td["next", keys.STATE, "predicates"].shape == (3, env.num_stages)
    assert env.num_stages == {"coffee": 3, "cup_retrieval": 5}[task]


def test_same_seed_same_pixels() -> None:
    def frames(seed: int) -> torch.Tensor:
        env = AvidEnv("coffee", "robot", seed=seed)
        torch.manual_seed(0)
        return env.rollout(4)["next", keys.PIXELS]

    a, b, c = frames(3), frames(3), frames(4)
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


def test_set_seed_resets_randomisation() -> None:
    env = AvidEnv("coffee", "robot")
    env.set_seed(11)
    first = env.reset()[keys.PIXELS]
    env.reset()
    env.set_seed(11)
    assert torch.equal(env.reset()[keys.PIXELS], first)


def test_image_size_is_configurable() -> None:
    env = AvidEnv("coffee", "robot", image_size=32, seed=0)
    assert env.reset()[keys.PIXELS].shape == (32, 32, 3)


def test_serial_parallel_and_transformed() -> None:
    serial = SerialEnv(2, lambda: AvidEnv("coffee", "robot", seed=0))
    check_env_specs(serial, seed=0)
    parallel = ParallelEnv(2, functools.partial(AvidEnv, "cup_retrieval", "robot"))
    try:
        parallel.set_seed(0)
        td = parallel.rollout(3)
        assert td[keys.PIXELS].shape == (2, 3, 64, 64, 3)
    finally:
        parallel.close()
    env = TransformedEnv(AvidEnv("coffee", "human", seed=0), StepCounter(max_steps=2))
    assert env.rollout(10).shape == (2,)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"task": "teapot"}, "teapot"),
        ({"embodiment": "octopus"}, "octopus"),
        ({"setting": "cup_on_moon"}, "cup_on_moon"),
        ({"image_size": 0}, "image_size"),
        ({"workspace_low": [0.3, 0.5, 0.1], "workspace_high": [0.1, 0.8, 0.4]}, "workspace"),
    ],
)
def test_bad_input_is_named(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        AvidEnv(**kwargs)

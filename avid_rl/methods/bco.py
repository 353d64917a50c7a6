"""Behavioural cloning from observation (BCO, Torabi et al. 2018).

An inverse model ``p(a_t | o_t, o_{t+1})`` is trained on the robot's own random data
(``robot_random``), labels every transition of the observation-only demonstrations with
an inferred action, and a policy is cloned from those labels. BCO(alpha): optionally the
policy is rolled out ``online_episodes`` times per iteration, the new transitions (with
their true actions) are added to the inverse model's data and the cycle repeats; those
frames are the method's online images. Demonstrations here are ``robot_demos`` (robot
observations, actions unused); :mod:`avid_rl.methods.full_video` swaps in translated
human demos.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from avid_rl import keys
from avid_rl.data.storage import FrameDataset
from avid_rl.files import save_checkpoint
from avid_rl.fitting import fit_minibatches
from avid_rl.methods.common import (
    SEEDS_PER_ITERATION,
    ConvPolicyNet,
    ConvTrunk,
    DataBudget,
    MethodRunner,
    NetPolicy,
    Trained,
    Translator,
    cfg_select,
    collect_online,
    fit_policy,
    online_seeds,
    require_dataset,
    to_net,
    transition_index,
)


class InverseModel(nn.Module):
    """``(o_t, o_{t+1})`` uint8 pairs -> action in [-1, 1] (frames stacked as 6 channels)."""

    def __init__(self, action_dim: int = 4, channels: int = 16, hidden: int = 64,
                 image_size: int = 64) -> None:
        super().__init__()
        self.trunk = ConvTrunk(6, hidden, channels, image_size)
        self.mlp = nn.Sequential(nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                                 nn.Linear(hidden, action_dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` float [N, 6, H, W] (see :func:`pair_input`)."""
        return torch.tanh(self.mlp(self.trunk(x)))

    @torch.no_grad()
    def infer(self, obs: torch.Tensor, next_obs: torch.Tensor, batch: int = 128) -> torch.Tensor:
        """Inferred actions [N, 4] of uint8 transitions ``obs -> next_obs``."""
        self.eval()
        out = [self(pair_input(obs[i:i + batch], next_obs[i:i + batch]))
               for i in range(0, obs.shape[0], batch)]
        return torch.cat(out) if out else torch.zeros(0, 4)


def pair_input(obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
    """Two uint8 frame batches -> float [N, 6, H, W]."""
    return torch.cat([to_net(obs), to_net(next_obs)], dim=1)


def transitions(frames: Any) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(o_t, a_t, o_{t+1})`` of every within-episode transition of a frame TensorDict."""
    ds = frames if isinstance(frames, FrameDataset) else FrameDataset(frames)
    idx = transition_index(ds)
    pixels = torch.as_tensor(ds.frames.get(keys.PIXELS))
    action = torch.as_tensor(ds.frames.get(keys.ACTION)).float()
    return pixels[idx].clone(), action[idx].clone(), pixels[idx + 1].clone()


def fit_inverse(model: InverseModel, obs: torch.Tensor, actions: torch.Tensor,
                next_obs: torch.Tensor, *, steps: int, batch_size: int, lr: float, seed: int,
                logger: object | None = None) -> list[float]:
    """MSE regression of the taken action from the transition it caused."""
    if obs.shape[0] == 0:
        raise ValueError("inverse model needs at least one transition")

    def batch_loss(gen: torch.Generator) -> torch.Tensor:
        idx = torch.randint(0, obs.shape[0], (min(batch_size, obs.shape[0]),), generator=gen)
        return nn.functional.mse_loss(model(pair_input(obs[idx], next_obs[idx])), actions[idx])

    return fit_minibatches(model, batch_loss, steps=steps, lr=lr, seed=seed,
                           name="bco_inverse", logger=logger)


class BCORunner(MethodRunner):
    """BCO from robot demo observations; BCO(alpha) when ``online_iterations > 0``."""

    name = "bco"
    needs = ("robot_demos", "robot_random")
    demo_dataset = "robot_demos"

    def __init__(self, inverse_steps: int = 2000, policy_steps: int = 2000,
                 batch_size: int = 64, lr: float = 1e-3, loss: str = "mse",
                 channels: int = 16, hidden: int = 64, augment_pad: int = 2,
                 online_iterations: int = 0, online_episodes: int = 5,
                 online_steps: int | None = None, online_noise: float = 0.1,
                 **common: Any) -> None:
        super().__init__(**common)
        self.inverse_steps, self.policy_steps = int(inverse_steps), int(policy_steps)
        self.batch_size, self.lr, self.loss = int(batch_size), float(lr), loss
        self.channels, self.hidden, self.augment_pad = int(channels), int(hidden), int(augment_pad)
        self.online_iterations, self.online_episodes = int(online_iterations), int(online_episodes)
        self.online_steps, self.online_noise = online_steps, float(online_noise)
        if self.online_iterations < 0 or self.online_episodes < 0:
            raise ValueError("online_iterations and online_episodes must be >= 0")

    def demo_frames(self, datasets: Mapping[str, FrameDataset],
                    translator: Translator | None) -> FrameDataset:
        """The observation-only demonstrations BC is cloned from (robot demos here)."""
        return require_dataset(datasets, self.demo_dataset, self.name)

    def pretraining_images(self, datasets: Mapping[str, FrameDataset],
                           translator: Translator | None) -> int:
        """Non-demo images used before any online data: the inverse model's random data."""
        return len(datasets["robot_random"])

    def train(self, cfg: Any, datasets: Mapping[str, FrameDataset], out_dir: Path, *,
              translator: Translator | None, env: Any) -> Trained:
        seed = int(cfg_select(cfg, "seed", 0))
        random = require_dataset(datasets, "robot_random", self.name)
        demos = self.demo_frames(datasets, translator)
        inv_obs, inv_act, inv_next = transitions(random)
        d_obs, _, d_next = transitions(demos)
        if d_obs.shape[0] == 0:
            raise ValueError(f"method {self.name!r}: demonstrations have no transitions")
        size = int(d_obs.shape[-2])
        inverse = InverseModel(4, self.channels, self.hidden, size)
        policy_net = ConvPolicyNet(4, self.channels, self.hidden, size)
        online_images, history = 0, []
        max_steps = int(self.online_steps or cfg_select(cfg, "task.demo_steps", 50))
        for it in range(self.online_iterations + 1):
            inv_losses = fit_inverse(inverse, inv_obs, inv_act, inv_next,
                                     steps=self.inverse_steps, batch_size=self.batch_size,
                                     lr=self.lr, seed=seed + it, logger=self.logger)
            inferred = inverse.infer(d_obs, d_next)
            pol_losses = fit_policy(policy_net, d_obs, inferred, steps=self.policy_steps,
                                    batch_size=self.batch_size, lr=self.lr, loss=self.loss,
                                    seed=seed + SEEDS_PER_ITERATION + it,
                                    augment_pad=self.augment_pad,
                                    desc=f"{self.name}_policy", logger=self.logger)
            history.append({"iteration": it, "inverse_loss": inv_losses[-1],
                            "policy_loss": pol_losses[-1]})
            if it == self.online_iterations or self.online_episodes == 0:
                break
            # BCO(alpha): fresh seeds for the online rollouts, disjoint from evaluation
            seeds = online_seeds(self.name, seed, self.online_episodes, it)
            online = collect_online(NetPolicy(policy_net, self.online_noise, seed + it), env,
                                    seeds, max_steps)
            online_images += online.shape[0]
            o, a, n = transitions(online)
            inv_obs, inv_act, inv_next = (torch.cat([inv_obs, o]), torch.cat([inv_act, a]),
                                          torch.cat([inv_next, n]))
        save_checkpoint({"inverse": inverse.state_dict(), "policy": policy_net.state_dict()},
                        out_dir / "bco.pt")
        budget = DataBudget(demo=len(demos),
                            pretraining=self.pretraining_images(datasets, translator),
                            online=online_images)
        inferred = inverse.infer(d_obs, d_next)
        return Trained(NetPolicy(policy_net), budget,
                       extra={"history": history,
                              "inferred_action_mean": inferred.mean(0).tolist(),
                              "inferred_action_std": inferred.std(0).tolist()
                              if inferred.shape[0] > 1 else None})


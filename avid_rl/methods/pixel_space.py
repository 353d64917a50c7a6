"""Pixel-space ablation: visual-foresight-style planning instead of latent planning.

As AVID, it is stage-aware and uses translated instruction images: per-stage success
classifiers ``C_0..C_S`` are trained on pixels (positives: the translated instruction
frames of stage ``i`` of the human demos; negatives: random robot frames). But the model
is an action-conditioned *pixel* predictor (a small conv encoder-decoder predicting the
next frame from frame + action, trained on random robot data, as in deep visual
foresight) and CEM optimises actions against ``log C_i`` of *predicted frames*. At
evaluation it runs AVID's own stage machine (the same α, K, attempt and reset steps, the
same seeds: :func:`avid_rl.learning.evaluate.run_policy_trial`) as a
:class:`PixelStagePolicy`. As in the paper the pixel model is not trained online.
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
from avid_rl.methods.bco import transitions
from avid_rl.methods.common import (
    ConvTrunk,
    DataBudget,
    MethodRunner,
    Trained,
    Translator,
    cfg_select,
    pixels_of,
    random_shift,
    require_dataset,
    to_net,
    translate_frames,
)
from avid_rl.planners.base import reseed_if_able


class PixelDynamics(nn.Module):
    """Next-frame predictor ``f(o_t, a_t) -> o_{t+1}`` (float [-0.5, 0.5], residual, U-Net)."""

    def __init__(self, action_dim: int = 4, channels: int = 16) -> None:
        super().__init__()
        c = channels
        self.down1 = nn.Sequential(nn.Conv2d(3, c, 4, 2, 1), nn.ReLU())  # H/2
        self.down2 = nn.Sequential(nn.Conv2d(c, 2 * c, 4, 2, 1), nn.ReLU())  # H/4
        self.down3 = nn.Sequential(nn.Conv2d(2 * c, 4 * c, 4, 2, 1), nn.ReLU())  # H/8
        self.action = nn.Linear(action_dim, 4 * c)
        self.mid = nn.Sequential(nn.Conv2d(8 * c, 4 * c, 3, 1, 1), nn.ReLU())
        self.up3 = nn.Sequential(nn.ConvTranspose2d(4 * c, 2 * c, 4, 2, 1), nn.ReLU())
        self.up2 = nn.Sequential(nn.ConvTranspose2d(4 * c, c, 4, 2, 1), nn.ReLU())
        self.up1 = nn.ConvTranspose2d(2 * c, 3, 4, 2, 1)

    def forward(self, x: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``x`` float [N, 3, H, W] in [-0.5, 0.5], ``action`` [N, A] -> next frame, same range."""
        h1 = self.down1(x)
        h2 = self.down2(h1)
        h3 = self.down3(h2)
        a = self.action(action)[:, :, None, None].expand(-1, -1, *h3.shape[-2:])
        h = self.mid(torch.cat([h3, a], 1))
        h = self.up3(h)
        h = self.up2(torch.cat([h, h2], 1))
        return (x + self.up1(torch.cat([h, h1], 1))).clamp(-0.5, 0.5)


class PixelStageClassifiers(nn.Module):
    """``C_0..C_S`` on pixels: a shared conv trunk with one success logit per stage."""

    def __init__(self, num_stages: int, channels: int = 16, hidden: int = 64,
                 image_size: int = 64) -> None:
        super().__init__()
        self.num_stages = int(num_stages)
        self.trunk = ConvTrunk(3, hidden, channels, image_size)
        self.heads = nn.Sequential(nn.ReLU(), nn.Linear(hidden, num_stages + 1))

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        """float [N, 3, H, W] -> logits [N, S + 1]."""
        return self.heads(self.trunk(x))

    def log_prob(self, x: torch.Tensor, stage: int) -> torch.Tensor:
        """``log C_stage(x)`` [N]."""
        if not 0 <= stage <= self.num_stages:
            raise ValueError(f"stage must be in 0..{self.num_stages}, got {stage}")
        return nn.functional.logsigmoid(self.logits(x)[:, stage])

    def prob(self, x: torch.Tensor, stage: int) -> torch.Tensor:
        return self.log_prob(x, stage).exp()


def instruction_frames(pixels: torch.Tensor, instruction: torch.Tensor, num_stages: int
                       ) -> dict[int, torch.Tensor]:
    """Frames marked ``instruction == i`` for i = 0..S; a stage without any is an error."""
    out = {}
    for i in range(num_stages + 1):
        sel = pixels[instruction == i]
        if sel.shape[0] == 0:
            raise ValueError(f"no instruction frame for stage {i} in the human demos")
        out[i] = sel
    return out


def fit_classifiers(clf: PixelStageClassifiers, positives: Mapping[int, torch.Tensor],
                    negatives: torch.Tensor, *, steps: int, batch_size: int, lr: float,
                    augment_pad: int, seed: int, logger: object | None = None) -> list[float]:
    """Balanced BCE per head: ``positives[i]`` vs random robot frames (uint8)."""
    half = max(1, batch_size // 2)
    y = torch.cat([torch.ones(half), torch.zeros(half)])

    def batch_loss(gen: torch.Generator) -> torch.Tensor:
        total = torch.zeros(())
        for i, pos in positives.items():
            p = pos[torch.randint(0, pos.shape[0], (half,), generator=gen)]
            n = negatives[torch.randint(0, negatives.shape[0], (half,), generator=gen)]
            x = random_shift(to_net(torch.cat([p, n])), augment_pad, gen)
            total = total + nn.functional.binary_cross_entropy_with_logits(clf.logits(x)[:, i], y)
        return total

    return fit_minibatches(clf, batch_loss, steps=steps, lr=lr, seed=seed,
                           name="pixel_classifiers", logger=logger)


def fit_dynamics(model: PixelDynamics, obs: torch.Tensor, actions: torch.Tensor,
                 next_obs: torch.Tensor, *, steps: int, batch_size: int, lr: float, seed: int,
                 logger: object | None = None) -> list[float]:
    """MSE next-frame regression on random robot transitions."""
    if obs.shape[0] == 0:
        raise ValueError("pixel dynamics needs at least one transition")

    def batch_loss(gen: torch.Generator) -> torch.Tensor:
        idx = torch.randint(0, obs.shape[0], (min(batch_size, obs.shape[0]),), generator=gen)
        return nn.functional.mse_loss(model(to_net(obs[idx]), actions[idx]),
                                      to_net(next_obs[idx]))

    return fit_minibatches(model, batch_loss, steps=steps, lr=lr, seed=seed,
                           name="pixel_dynamics", logger=logger)


class PixelDynamicsModel(nn.Module):
    """Pixel dynamics seen as a "latent" model: the state is the flattened float frame, so
    the one CEM (:class:`~avid_rl.planners.LatentCEM`) plans in pixel space too."""

    def __init__(self, model: PixelDynamics, frame_shape: tuple[int, int, int]) -> None:
        super().__init__()
        self.model, self.frame_shape = model, tuple(frame_shape)

    def flat(self, frame: torch.Tensor) -> torch.Tensor:
        return frame.reshape(*frame.shape[:-3], -1)

    def frames(self, state: torch.Tensor) -> torch.Tensor:
        return state.reshape(*state.shape[:-1], *self.frame_shape)

    def transition(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        x = self.frames(state.reshape(-1, state.shape[-1]))
        nxt = self.model(x, action.reshape(-1, action.shape[-1]))
        return self.flat(nxt).reshape(state.shape)


class PixelCEM:
    """CEM in pixel space: :class:`~avid_rl.planners.LatentCEM` (the one CEM) over
    :class:`PixelDynamicsModel`, scored by ``log C_stage`` of the predicted frames."""

    def __init__(self, model: PixelDynamics, classifiers: PixelStageClassifiers,
                 horizon: int = 5, num_candidates: int = 64, num_elites: int = 8,
                 iterations: int = 3, init_std: float = 1.0, min_std: float = 0.05,
                 reward_on: str = "last", seed: int = 0, image_size: int = 64) -> None:
        from avid_rl.planners import LatentCEM

        self.model, self.classifiers = model, classifiers
        self.dynamics = PixelDynamicsModel(model, (3, image_size, image_size))
        self.stage = 1
        self.cem = LatentCEM(self.dynamics, self._reward, action_dim=4, horizon=horizon,
                             num_candidates=num_candidates, num_elites=num_elites,
                             iterations=iterations, init_std=init_std, min_std=min_std,
                             warm_start=False, reward_on=reward_on, keep_mean=True,
                             fused=False, seed=seed)

    def _reward(self, states: torch.Tensor) -> torch.Tensor:
        frames = self.dynamics.frames(states.reshape(-1, states.shape[-1]))
        return self.classifiers.log_prob(frames, self.stage).reshape(states.shape[:-1])

    @torch.no_grad()
    def reseed(self, seed: int) -> None:
        """Restart the sampling generator for one evaluation trial."""
        self.cem.reseed(seed)

    def plan(self, pixels: torch.Tensor, stage: int) -> torch.Tensor:
        """Action sequence [H, 4] towards ``C_stage`` from uint8 ``pixels [H, W, 3]``."""
        self.stage = int(stage)
        state = self.dynamics.flat(to_net(pixels))  # [1, 3*H*W]
        return self.cem.plan(state.reshape(1, -1))[0].clamp(-1, 1)


class PixelStagePolicy:
    """The pixel-space ablation as the evaluator's StagePolicy: pixel classifiers score,
    pixel CEM plans. The forward/reset stage machine is AVID's evaluation's own
    (:func:`avid_rl.learning.evaluate.run_policy_trial`), with the same α, K and steps."""

    stage_aware = True

    def __init__(self, planner: PixelCEM, replan_every: int = 1) -> None:
        self.planner, self.replan_every = planner, max(1, int(replan_every))
        self.reset()

    def reset(self) -> None:
        self._plan: torch.Tensor | None = None
        self._plan_t = 0

    def reseed(self, seed: int) -> None:
        reseed_if_able(self.planner, seed)

    def prob(self, pixels: torch.Tensor, state: dict[str, Any], stage: int) -> float:
        with torch.no_grad():
            return float(self.planner.classifiers.prob(to_net(pixels), stage)[0])

    def act(self, pixels: torch.Tensor, state: dict[str, Any], stage: int) -> torch.Tensor:
        if self._plan is None or self._plan_t >= min(self.replan_every, self._plan.shape[0]):
            self._plan, self._plan_t = self.planner.plan(pixels, stage), 0
        action = self._plan[self._plan_t]
        self._plan_t += 1
        return action


class PixelSpaceRunner(MethodRunner):
    """Visual-foresight ablation: pixel dynamics + pixel classifiers + stage-wise CEM."""

    name = "pixel_space"
    needs = ("human_demos", "human_random", "robot_random")
    translated = True

    def __init__(self, dynamics_steps: int = 2000, classifier_steps: int = 1000,
                 batch_size: int = 32, lr: float = 1e-3, channels: int = 16, hidden: int = 64,
                 augment_pad: int = 2, replan_every: int = 1,
                 planner: Mapping[str, Any] | None = None, **common: Any) -> None:
        super().__init__(**common)
        self.dynamics_steps, self.classifier_steps = int(dynamics_steps), int(classifier_steps)
        self.batch_size, self.lr = int(batch_size), float(lr)
        self.channels, self.hidden, self.augment_pad = int(channels), int(hidden), int(augment_pad)
        self.replan_every = int(replan_every)
        self.planner_cfg = dict(planner or {})

    def train(self, cfg: Any, datasets: Mapping[str, FrameDataset], out_dir: Path, *,
              translator: Translator | None, env: Any) -> Trained:
        seed = int(cfg_select(cfg, "seed", 0))
        random = require_dataset(datasets, "robot_random", self.name)
        human = require_dataset(datasets, "human_demos", self.name)
        num_stages = int(env.num_stages)
        obs, act, nxt = transitions(random)
        size = int(obs.shape[-2])
        dyn = PixelDynamics(4, self.channels)
        dyn_losses = fit_dynamics(dyn, obs, act, nxt, steps=self.dynamics_steps,
                                  batch_size=self.batch_size, lr=self.lr, seed=seed,
                                  logger=self.logger)
        instr = torch.as_tensor(human.frames.get(keys.INSTRUCTION))
        marked = instr >= 0
        translated = translate_frames(human.frames[marked], translator)
        positives = instruction_frames(translated, instr[marked], num_stages)
        clf = PixelStageClassifiers(num_stages, self.channels, self.hidden, size)
        clf_losses = fit_classifiers(clf, positives, pixels_of(random),
                                     steps=self.classifier_steps, batch_size=self.batch_size,
                                     lr=self.lr, augment_pad=self.augment_pad, seed=seed + 1,
                                     logger=self.logger)
        save_checkpoint({"dynamics": dyn.state_dict(), "classifiers": clf.state_dict()},
                        out_dir / "pixel_space.pt")
        planner = PixelCEM(dyn, clf, seed=seed, image_size=size, **self.planner_cfg)
        policy = PixelStagePolicy(planner, self.replan_every)
        pretraining = len(random)
        if translator is not None and "human_random" in datasets:
            pretraining += len(datasets["human_random"])
        return Trained(policy, DataBudget(demo=len(human), pretraining=pretraining, online=0),
                       extra={"dynamics_loss": dyn_losses[-1] if dyn_losses else None,
                              "classifier_loss": clf_losses[-1] if clf_losses else None})

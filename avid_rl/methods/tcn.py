"""Single-view time-contrastive networks (TCN, Sermanet et al. 2018) as in paper §V-A.

An embedding ``phi`` is learned with a triplet loss inside each video (positives within
``pos_window`` frames of the anchor, negatives at least ``neg_gap`` frames away) on the
human demonstration videos and the random robot videos, so that it lines up task
progress across the two embodiments. For fairness the paper uses AVID's RL subroutine:
here the world model (:class:`~avid_rl.world_model.model.WorldModel`, trained on random
robot data) and latent CEM (:class:`~avid_rl.planners.cem.LatentCEM`), with the reward
``-||phi(human demo frame at t) - phi(decode(predicted latent at t))||``: the embedding of
the time-aligned demo frame (averaged over demos) is the target at each predicted step,
as TCN imitates a demonstration trajectory. Not stage-aware (Table I): no classifiers, no
resets. ``online_iterations`` rounds roll the planner and fine-tune the world model on
the new frames (online images).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn

from avid_rl import keys
from avid_rl.data.storage import FrameDataset
from avid_rl.files import save_checkpoint
from avid_rl.fitting import fit_minibatches
from avid_rl.methods.common import (
    ConvTrunk,
    DataBudget,
    MethodRunner,
    Trained,
    Translator,
    cfg_select,
    collect_online,
    episodes_of,
    online_seeds,
    pixels_of,
    random_shift,
    require_dataset,
    to_net,
)
from avid_rl.world_model.classifiers import encode_in_batches

# the frame keys the world model needs; privileged state is dropped so online frames fit
STORED_KEYS = (keys.PIXELS, keys.ACTION, keys.EPISODE, keys.STEP, keys.STAGE, keys.INSTRUCTION)


class TCNEmbedding(nn.Module):
    """``phi``: float images [N, 3, H, W] in [-0.5, 0.5] -> unit-norm embeddings [N, E]."""

    def __init__(self, embed_dim: int = 32, channels: int = 16, image_size: int = 64) -> None:
        super().__init__()
        self.trunk = ConvTrunk(3, embed_dim, channels, image_size)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return nn.functional.normalize(self.trunk(x), dim=-1)

    @torch.no_grad()
    def embed_pixels(self, pixels: torch.Tensor, batch: int = 256) -> torch.Tensor:
        """Embeddings [N, E] of uint8 pixels [N, H, W, 3]."""
        out = [self(to_net(pixels[i:i + batch])) for i in range(0, pixels.shape[0], batch)]
        return torch.cat(out)


def sample_triplets(videos: Sequence[tuple[int, int]], n: int, pos_window: int, neg_gap: int,
                    gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(anchor, positive, negative) flat indices, all three from the same video."""
    usable = [(a, b) for a, b in videos if b - a > neg_gap]
    if not usable:
        raise ValueError(f"no video is longer than neg_gap={neg_gap} frames; lower neg_gap")
    which = torch.randint(0, len(usable), (n,), generator=gen)
    starts = torch.tensor([usable[i][0] for i in which.tolist()])
    lengths = torch.tensor([usable[i][1] - usable[i][0] for i in which.tolist()])
    anchor = (torch.rand(n, generator=gen) * lengths).long()
    offset = torch.randint(-pos_window, pos_window + 1, (n,), generator=gen)
    positive = (anchor + offset).clamp(min=0).minimum(lengths - 1)
    # negatives: uniform over frames at least neg_gap away (rejection, bounded tries)
    negative = (torch.rand(n, generator=gen) * lengths).long()
    for _ in range(50):
        bad = (negative - anchor).abs() < neg_gap
        if not bad.any():
            break
        negative[bad] = (torch.rand(int(bad.sum()), generator=gen) * lengths[bad]).long()
    far = torch.where(anchor >= lengths // 2, torch.zeros_like(anchor), lengths - 1)
    negative = torch.where((negative - anchor).abs() < neg_gap, far, negative)
    return starts + anchor, starts + positive, starts + negative


def fit_tcn(net: TCNEmbedding, pixels: torch.Tensor, videos: Sequence[tuple[int, int]], *,
            steps: int, batch_size: int, lr: float, margin: float, pos_window: int,
            neg_gap: int, augment_pad: int, seed: int, logger: object | None = None
            ) -> list[float]:
    """Triplet-margin training of ``phi`` on uint8 ``pixels`` cut into ``videos``."""
    loss_fn = nn.TripletMarginLoss(margin=margin)

    def batch_loss(gen: torch.Generator) -> torch.Tensor:
        a, p, n = sample_triplets(videos, batch_size, pos_window, neg_gap, gen)
        x = random_shift(to_net(pixels[torch.cat([a, p, n])]), augment_pad, gen)
        return loss_fn(*net(x).split(batch_size))

    return fit_minibatches(net, batch_loss, steps=steps, lr=lr, seed=seed, name="tcn",
                           logger=logger)


def demo_targets(net: TCNEmbedding, pixels: torch.Tensor, videos: Sequence[tuple[int, int]]
                 ) -> torch.Tensor:
    """Target embedding per time step [T, E]: mean over demos of ``phi(demo frame t)``.

    Shorter demos hold their last frame (the finished task) up to the longest length.
    """
    length = max(b - a for a, b in videos)
    emb = net.embed_pixels(pixels)
    rows = []
    for a, b in videos:
        idx = torch.arange(length).clamp(max=b - a - 1) + a
        rows.append(emb[idx])
    return torch.stack(rows).mean(0)


class AmortizedEmbedding(nn.Module):
    """``psi``: latent [N, D] -> unit-norm embedding [N, E], regressed on
    ``phi(decode(latent))`` so that TCN's reward costs one MLP per candidate step instead of
    a decode and a conv net (benchmarks/bench_methods.py)."""

    def __init__(self, latent_dim: int, embed_dim: int, hidden: int = 256) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(latent_dim, hidden), nn.ReLU(),
                                 nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, embed_dim))

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        return nn.functional.normalize(self.net(latent), dim=-1)


@torch.no_grad()
def decoded_embeddings(tcn: TCNEmbedding, model: Any, latents: torch.Tensor,
                       chunk: int = 512) -> torch.Tensor:
    """``phi(decode(z))`` [N, E] for latents [N, D], in chunks (the paper's TCN reward input)."""
    return torch.cat([tcn(model.decode(latents[i:i + chunk]).clamp(0, 1) - 0.5)
                      for i in range(0, latents.shape[0], chunk)])


def fit_amortized(tcn: TCNEmbedding, model: Any, latents: torch.Tensor, *, steps: int,
                  batch_size: int = 256, lr: float = 1e-3, seed: int = 0,
                  logger: object | None = None) -> tuple[AmortizedEmbedding, float]:
    """``psi`` fitted to ``phi(decode(z))`` on ``latents`` (every 10th held out), and its
    held-out agreement: the mean cosine similarity of psi(z) and phi(decode(z))."""
    targets = decoded_embeddings(tcn, model, latents)
    held = torch.arange(latents.shape[0]) % 10 == 0
    z_tr, y_tr = latents[~held], targets[~held]
    psi = AmortizedEmbedding(latents.shape[1], targets.shape[1])

    def batch_loss(gen: torch.Generator) -> torch.Tensor:
        i = torch.randint(z_tr.shape[0], (batch_size,), generator=gen)
        return (psi(z_tr[i]) - y_tr[i]).pow(2).sum(-1).mean()

    fit_minibatches(psi, batch_loss, steps=steps, lr=lr, seed=seed, name="tcn_amortized",
                    logger=logger)
    psi.requires_grad_(False)
    with torch.no_grad():
        cosine = float((psi(latents[held]) * targets[held]).sum(-1).mean()) if held.any() else 1.0
    return psi, cosine


class TCNReward:
    """``reward_fn`` for :class:`LatentCEM`: ``-||phi(decode(z_t)) - target_t||``.

    ``time`` is the env step the plan starts from (set by :class:`TCNPolicy`); with the
    planner's ``[B, N, L, D]`` latents the target of predicted step ``k`` is
    ``targets[time + 1 + k]``; a ``[..., D]`` input (``reward_on="last"``) uses
    ``targets[time + horizon]``.
    """

    def __init__(self, tcn: TCNEmbedding, model: Any, targets: torch.Tensor,
                 horizon_len: int, chunk: int = 512,
                 amortized: AmortizedEmbedding | None = None) -> None:
        self.tcn, self.model, self.targets = tcn, model, targets
        self.horizon_len, self.chunk, self.time = int(horizon_len), int(chunk), 0
        self.amortized = amortized  # psi(z) in place of phi(decode(z)) when set

    @torch.no_grad()
    def embed_latents(self, latents: torch.Tensor) -> torch.Tensor:
        flat = latents.reshape(-1, latents.shape[-1])
        if self.amortized is not None:
            emb = self.amortized(flat)
        else:
            emb = decoded_embeddings(self.tcn, self.model, flat, self.chunk)
        return emb.reshape(*latents.shape[:-1], -1)

    def __call__(self, latents: torch.Tensor) -> torch.Tensor:
        emb = self.embed_latents(latents)
        last = self.targets.shape[0] - 1
        if latents.ndim == 4:
            idx = (torch.arange(latents.shape[-2]) + self.time + 1).clamp(max=last)
            target = self.targets[idx]  # [L, E] broadcasts over [B, N, L, E]
        else:
            target = self.targets[min(self.time + self.horizon_len, last)]
        return -(emb - target).norm(dim=-1)


class TCNPolicy:
    """Encode the frame, point the reward at the current time, plan with latent CEM."""

    def __init__(self, model: Any, planner: Any, reward: TCNReward) -> None:
        self.model, self.planner, self.reward = model, planner, reward
        self.t = 0

    def reset(self) -> None:
        self.t = 0
        self.reward.time = 0
        self.planner.reset()

    def reseed(self, seed: int) -> None:
        self.planner.reseed(seed)

    @torch.no_grad()
    def __call__(self, obs: TensorDictBase) -> torch.Tensor:
        latent = self.model.encode(obs.get(keys.PIXELS).unsqueeze(0))[0]
        self.reward.time = self.t
        action = self.planner.act(latent)[0]
        self.t += 1
        return action


class TCNRunner(MethodRunner):
    """Single-view TCN reward + AVID's world model and latent CEM."""

    name = "tcn"
    needs = ("human_demos", "robot_random")
    # set by run_method to share AVID's RL subroutine: () -> WorldModel (the pipeline's
    # cached model) and (model, reward_fn) -> planner (``cfg.planner``); None: build our own
    world_model_provider: Any = None
    planner_factory: Any = None

    def __init__(self, embed_dim: int = 32, channels: int = 16, tcn_steps: int = 1000,
                 batch_size: int = 32, lr: float = 3e-4, margin: float = 0.2,
                 pos_window: int = 2, neg_gap: int = 8, augment_pad: int = 2,
                 world_model: Mapping[str, Any] | None = None,
                 world_model_train: Mapping[str, Any] | None = None,
                 planner: Mapping[str, Any] | None = None, online_iterations: int = 0,
                 online_episodes: int = 5, online_train_steps: int = 200,
                 amortize_steps: int = 0, amortize_frames: int = 4000,
                 shared_rl: bool = True, **common: Any) -> None:
        super().__init__(**common)
        self.embed_dim, self.channels = int(embed_dim), int(channels)
        self.tcn_steps, self.batch_size, self.lr = int(tcn_steps), int(batch_size), float(lr)
        self.margin, self.pos_window, self.neg_gap = float(margin), int(pos_window), int(neg_gap)
        self.augment_pad = int(augment_pad)
        self.world_model_cfg = dict(world_model or {})
        self.world_model_train = dict(world_model_train or {})
        self.planner_cfg = dict(planner or {})
        self.online_iterations, self.online_episodes = int(online_iterations), int(online_episodes)
        self.online_train_steps = int(online_train_steps)
        if amortize_steps < 0 or amortize_frames < 1:
            raise ValueError(f"tcn: amortize_steps must be >= 0 and amortize_frames >= 1, got "
                             f"{amortize_steps} and {amortize_frames}")
        self.amortize_steps, self.amortize_frames = int(amortize_steps), int(amortize_frames)

    def _amortize(self, tcn: TCNEmbedding, model: Any, pixels: torch.Tensor,
                  seed: int) -> tuple[AmortizedEmbedding, float]:
        """psi on the latents of ``amortize_frames`` random robot frames and of the model's
        predictions 1-4 random steps ahead of them (what the planner scores)."""
        gen = torch.Generator().manual_seed(seed)
        n = min(self.amortize_frames, pixels.shape[0])
        pick = torch.randperm(pixels.shape[0], generator=gen)[:n]
        z = encode_in_batches(lambda px: model.encode(px)[0], pixels[pick])
        with torch.no_grad():
            ahead, zk = [], z
            for _ in range(4):
                zk = model.transition(zk, torch.rand(n, model.action_dim, generator=gen) * 2 - 1)
                ahead.append(zk)
        latents = torch.cat([z, torch.cat(ahead)[torch.randperm(4 * n, generator=gen)[:n]]])
        return fit_amortized(tcn, model, latents, steps=self.amortize_steps, seed=seed,
                             logger=self.logger)

    def build_planner(self, model: Any, reward: TCNReward, seed: int) -> Any:
        if self.planner_factory is not None:
            return self.planner_factory(model, reward)
        from avid_rl.planners.cem import LatentCEM

        return LatentCEM(model, reward, action_dim=4, seed=seed, **self.planner_cfg)

    def train(self, cfg: Any, datasets: Mapping[str, FrameDataset], out_dir: Path, *,
              translator: Translator | None, env: Any) -> Trained:
        from avid_rl.world_model.model import WorldModel
        from avid_rl.world_model.train import train_world_model

        seed = int(cfg_select(cfg, "seed", 0))
        human = require_dataset(datasets, "human_demos", self.name)
        random = require_dataset(datasets, "robot_random", self.name)
        h_pix, r_pix = pixels_of(human), pixels_of(random)
        size = int(h_pix.shape[-2])
        h_videos = episodes_of(human)
        videos = h_videos + [(a + len(human), b + len(human)) for a, b in episodes_of(random)]
        tcn = TCNEmbedding(self.embed_dim, self.channels, size)
        tcn_losses = fit_tcn(tcn, torch.cat([h_pix, r_pix]), videos, steps=self.tcn_steps,
                             batch_size=self.batch_size, lr=self.lr, margin=self.margin,
                             pos_window=self.pos_window, neg_gap=self.neg_gap,
                             augment_pad=self.augment_pad, seed=seed, logger=self.logger)
        save_checkpoint(tcn.state_dict(), out_dir / "tcn.pt")
        targets = demo_targets(tcn, h_pix, h_videos)

        wm_train = {"seed": seed, **self.world_model_train}
        robot = FrameDataset(random.frames.select(*STORED_KEYS).to_tensordict(), dict(random.meta))
        if self.world_model_provider is not None:  # AVID's own (cached) world model
            model = self.world_model_provider()
            wm_stats = {"source": "pipeline world_model phase"}
        else:
            model = WorldModel(image_size=size, action_dim=4, **self.world_model_cfg)
            wm_stats = train_world_model(model, robot, wm_train, out_dir / "world_model",
                                         logger=self.logger)
        model.eval()
        for p in model.parameters():
            p.requires_grad_(False)
        reward = TCNReward(tcn, model, targets, 1)
        amortized_cosine = None
        if self.amortize_steps > 0:
            reward.amortized, amortized_cosine = self._amortize(tcn, model, r_pix, seed)
        planner = self.build_planner(model, reward, seed)
        reward.horizon_len = int(getattr(planner, "horizon", 1)) * int(
            getattr(planner, "action_repeat", 1))
        policy = TCNPolicy(model, planner, reward)

        online_images = 0
        max_steps = self.max_steps(cfg)
        steps_done = int(wm_stats.get("step", 0) or 0)
        for it in range(self.online_iterations):
            seeds = online_seeds(self.name, seed, self.online_episodes, it)
            new = collect_online(policy, env, seeds, max_steps)
            online_images += new.shape[0]
            robot.extend(new)
            for p in model.parameters():
                p.requires_grad_(True)
            steps_done += self.online_train_steps
            wm_stats = train_world_model(model, robot, {**wm_train, "steps": steps_done,
                                                        "resume": True},
                                         out_dir / "world_model", logger=self.logger)
            model.eval()
            for p in model.parameters():
                p.requires_grad_(False)
            if self.amortize_steps > 0:  # the decoder moved: refit psi to it
                reward.amortized, amortized_cosine = self._amortize(tcn, model, r_pix, seed)
        return Trained(policy, DataBudget(demo=len(human), pretraining=len(random),
                                          online=online_images),
                       extra={"tcn_loss": tcn_losses[-1] if tcn_losses else None,
                              "amortized_cosine": amortized_cosine,
                              "world_model": {k: v for k, v in wm_stats.items()
                                              if isinstance(v, int | float | str)}})

"""The ELBO of AVID §III-B as a TorchRL ``LossModule``.

    ELBO = sum_t E_q[log p(o_t | s_t)] - KL(q(s_1 | o_1) || N(0, I))
           - sum_{t=1}^{T-1} E_q[ KL(q(s_{t+1} | o_{t+1}) || p(s_{t+1} | s_t, a_t)) ]

with ``s_t ~ q(s_t | o_t)`` reparameterised (one sample). The reconstruction likelihood is a
Gaussian with fixed std ``obs_std`` on pixels in [0, 1]. Optional, off by default (so the
objective is exactly the paper's): ``free_nats`` (each KL term, summed over latent dims,
is clamped from below, per time step) and ``kl_balance`` (Dreamer-v2 balancing of the
dynamics KL: ``alpha KL(sg(q) || p) + (1 - alpha) KL(q || sg(p))``) and ``overshoot``: a
weight on the open-loop error of the *mean* dynamics rolled from the first frame's encoder
mean over the whole sequence against the encoder means (targets and start detached, so it
trains only the dynamics, and divided by the latent variance, so it is scale-free). That is
exactly what the planner rolls out; the ELBO trains the dynamics only one step at a time,
from sampled latents, with a learned prior std that makes mean errors cheap.
``inverse_dynamics`` (off by default) weighs the squared error of the model's inverse head
predicting ``a_t`` from the sampled ``(s_t, s_{t+1})``, in nats per frame per unit of mean
squared action error. Its gradient reaches the encoder, so the latent keeps what the
robot's own actions change even where the change is a few pixels (the grip); it uses only
the robot's actions, never the simulator's state.
``foreground_weight`` (0 by default) multiplies the squared error of every pixel that differs
from a fixed ``background`` frame (the per-pixel median of the training frames, see
:func:`median_frame`) by more than ``FOREGROUND_THRESHOLD`` in any channel by
``1 + foreground_weight``: a per-pixel likelihood precision. A gripper of a few pixels adds
little to the plain pixel loss, so the latent learns where it is late or not at all; the
weight makes what moves or varies between episodes (arm, cup) count, from pixels only.
``proprio`` (0 by default) weighs the squared error, in units of each reading's standard
deviation, of the model's proprio head predicting the robot's own sensor readings
(:data:`avid_rl.keys.PROPRIO`: tcp position and finger closure) from the sampled ``s_t``.
Its gradient reaches the encoder, so the latent has to keep where the gripper is and how
closed it is; the readings are targets only, so the encoder still reads pixels alone and
encodes translated human frames, which have no such readings, the same way. With the
model's ``proprio_head='latent'`` the readings are the first coordinates of ``s_t`` itself
(no head), so the encoder has to read them from the pixels into one place each.

All terms are reported per frame (divided by T) so numbers do not depend on ``seq_len``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from avid_rl import keys
from avid_rl.world_model.model import (
    POST_LOC,
    POST_SCALE,
    PRIOR_LOC,
    PRIOR_SCALE,
    RECON,
    WorldModel,
    pixels_to_float,
)

FOREGROUND_THRESHOLD = 0.1  # in [0, 1] pixel units, max over channels


def check_proprio_keys(names: Sequence[str]) -> None:
    """Refuse any STATE entry that is not one of the robot's own sensors (keys.PROPRIO)."""
    bad = [n for n in names if n not in keys.PROPRIO]
    if bad or not names:
        raise ValueError(f"proprio_keys {list(names)}: only the robot's own sensor readings "
                         f"{list(keys.PROPRIO)} may train the world model; {bad} would read "
                         "the simulator's privileged state")


def proprio_readings(frames: TensorDictBase, names: Sequence[str]) -> torch.Tensor:
    """The readings ``names`` of ``frames[..., STATE]``, concatenated: ``[..., P]`` float."""
    state = frames.get(keys.STATE, None)
    missing = [n for n in names if state is None or n not in state.keys()]
    if missing:
        raise ValueError(f"frames have no {keys.STATE}/{missing} readings for the proprio "
                         "head (it needs robot frames recorded with their sensor readings)")
    return torch.cat([state.get(n).float().reshape(*frames.batch_size, -1) for n in names], -1)


@torch.no_grad()
def median_frame(pixels: torch.Tensor, max_frames: int = 2048) -> torch.Tensor:
    """Per-pixel median of up to ``max_frames`` evenly spaced uint8 frames ``[N, H, W, 3]``.

    Returns float ``[3, H, W]`` in [0, 1]: the static scene, the background of
    ``foreground_weight``.
    """
    if pixels.ndim != 4 or pixels.shape[0] == 0:
        raise ValueError(f"need frames [N, H, W, 3] with N >= 1, got {tuple(pixels.shape)}")
    idx = torch.linspace(0, pixels.shape[0] - 1, min(max_frames, pixels.shape[0])).long()
    return pixels_to_float(pixels[idx]).median(0).values


def gaussian_kl(loc_q: torch.Tensor, scale_q: torch.Tensor, loc_p: torch.Tensor,
                scale_p: torch.Tensor) -> torch.Tensor:
    """KL(N(loc_q, scale_q) || N(loc_p, scale_p)) for diagonal Gaussians, summed over dim -1."""
    var_ratio = (scale_q / scale_p).pow(2)
    t1 = ((loc_q - loc_p) / scale_p).pow(2)
    return 0.5 * (var_ratio + t1 - 1 - var_ratio.log()).sum(-1)


class WorldModelLoss(LossModule):
    """Negative ELBO on sequences ``[B, T]`` (keys ``pixels`` uint8, ``action`` float).

    ``forward`` returns ``loss_reconstruction``, ``loss_kl_init``, ``loss_kl_dynamics``
    (their sum is the loss to minimise) plus detached diagnostics ``elbo`` (nats per frame,
    without free nats), ``kl_init``, ``kl_dynamics`` and ``recon_mse``.
    """

    def __init__(self, model: WorldModel, obs_std: float = 0.1, free_nats: float = 0.0,
                 kl_balance: float | None = None, kl_scale: float = 1.0,
                 overshoot: float = 0.0, inverse_dynamics: float = 0.0,
                 foreground_weight: float = 0.0, background: torch.Tensor | None = None,
                 proprio: float = 0.0, proprio_keys: Sequence[str] = keys.PROPRIO,
                 proprio_mean: torch.Tensor | None = None,
                 proprio_std: torch.Tensor | None = None) -> None:
        super().__init__()
        if proprio < 0:
            raise ValueError(f"proprio must be >= 0, got {proprio}")
        self.proprio = float(proprio)
        self.proprio_keys = tuple(proprio_keys)
        if proprio > 0:
            check_proprio_keys(self.proprio_keys)
            if model.proprio_net is None:
                raise ValueError("world_model.train.proprio > 0 needs the model's proprio head: "
                                 "set world_model.build.proprio_dim to the readings' size")
            if proprio_mean is None or proprio_std is None:
                raise ValueError("proprio > 0 needs the readings' mean and std")
            head_dim = int(model.config["proprio_dim"])
            if proprio_mean.shape != (head_dim,):
                raise ValueError(f"the proprio readings {self.proprio_keys} have "
                                 f"{proprio_mean.numel()} numbers but build.proprio_dim is "
                                 f"{head_dim}")
            self.register_buffer("proprio_mean", proprio_mean.float())
            self.register_buffer("proprio_std", proprio_std.float().clamp_min(1e-6))
        if foreground_weight < 0:
            raise ValueError(f"foreground_weight must be >= 0, got {foreground_weight}")
        if foreground_weight > 0:
            if background is None:
                raise ValueError("foreground_weight > 0 needs a background frame [3, H, W]")
            if background.shape != (3, model.image_size, model.image_size):
                raise ValueError(f"background must be [3, {model.image_size}, "
                                 f"{model.image_size}], got {tuple(background.shape)}")
            self.register_buffer("background", background.float())
        self.foreground_weight = float(foreground_weight)
        if inverse_dynamics < 0:
            raise ValueError(f"inverse_dynamics must be >= 0, got {inverse_dynamics}")
        if inverse_dynamics > 0 and model.inverse_net is None:
            raise ValueError("world_model.train.inverse_dynamics > 0 needs the model's inverse "
                             "head: set world_model.build.inverse_head=true")
        self.inverse_dynamics = float(inverse_dynamics)
        if overshoot < 0:
            raise ValueError(f"overshoot must be >= 0, got {overshoot}")
        self.overshoot = float(overshoot)
        if obs_std <= 0:
            raise ValueError(f"obs_std must be > 0, got {obs_std}")
        if kl_balance is not None and not 0.0 <= kl_balance <= 1.0:
            raise ValueError(f"kl_balance must be in [0, 1] or None, got {kl_balance}")
        self.model = model
        self.obs_std, self.free_nats, self.kl_balance, self.kl_scale = (
            float(obs_std), float(free_nats), kl_balance, float(kl_scale))

    def _free(self, kl: torch.Tensor) -> torch.Tensor:
        return kl.clamp(min=self.free_nats) if self.free_nats > 0 else kl

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        if tensordict.batch_dims != 2:
            raise ValueError("expected sequences [B, T], "
                             f"got batch size {tuple(tensordict.batch_size)}")
        B, T = tensordict.batch_size
        if T < 2:
            raise ValueError(f"sequences need T >= 2 frames, got {T}")
        td = TensorDict({keys.PIXELS: tensordict.get(keys.PIXELS)}, batch_size=[B, T])
        self.model.encoder(td)
        loc, scale = td.get(POST_LOC), td.get(POST_SCALE)
        latent = loc + scale * torch.randn_like(loc)  # s_t ~ q(s_t | o_t), reparameterised

        td.set(keys.LATENT, latent)
        self.model.decoder(td)
        target = pixels_to_float(td.get(keys.PIXELS))
        sq = (td.get(RECON) - target).pow(2)
        n_pix = sq[0, 0].numel()
        log_lik = (-0.5 * sq.flatten(2).sum(-1) / self.obs_std**2
                   - n_pix * (math.log(self.obs_std) + 0.5 * math.log(2 * math.pi)))  # [B, T]
        if self.foreground_weight > 0:
            fg = ((target - self.background).abs().amax(-3, keepdim=True)
                  > FOREGROUND_THRESHOLD).to(sq.dtype)  # [B, T, 1, H, W]
            extra = self.foreground_weight * (fg * sq).flatten(2).sum(-1)
            loss_log_lik = log_lik - 0.5 * extra / self.obs_std**2
        else:
            loss_log_lik = log_lik

        kl_init = gaussian_kl(loc[:, 0], scale[:, 0], torch.zeros_like(loc[:, 0]),
                              torch.ones_like(scale[:, 0]))  # [B]

        action = tensordict.get(keys.ACTION)[:, :-1].to(latent.dtype)
        dyn_td = TensorDict({keys.LATENT: latent[:, :-1], keys.ACTION: action},
                            batch_size=[B, T - 1])
        self.model.dynamics_module(dyn_td)
        p_loc, p_scale = dyn_td.get(PRIOR_LOC), dyn_td.get(PRIOR_SCALE)
        q_loc, q_scale = loc[:, 1:], scale[:, 1:]
        kl_dyn = gaussian_kl(q_loc, q_scale, p_loc, p_scale)  # [B, T-1]
        if self.kl_balance is None:
            kl_dyn_loss = self._free(kl_dyn)
        else:
            a = self.kl_balance
            kl_prior = gaussian_kl(q_loc.detach(), q_scale.detach(), p_loc, p_scale)
            kl_post = gaussian_kl(q_loc, q_scale, p_loc.detach(), p_scale.detach())
            kl_dyn_loss = a * self._free(kl_prior) + (1 - a) * self._free(kl_post)

        loss_rec = -loss_log_lik.sum(1).mean() / T
        loss_kl_init = self.kl_scale * self._free(kl_init).mean() / T
        loss_kl_dyn = self.kl_scale * kl_dyn_loss.sum(1).mean() / T
        elbo = (log_lik.sum(1) - kl_init - kl_dyn.sum(1)).mean() / T
        out = {}
        if self.overshoot > 0:
            means = loc.detach()
            z, preds = means[:, 0], []
            for t in range(T - 1):
                z = self.model.transition(z, action[:, t])
                preds.append(z)
            err = (torch.stack(preds, 1) - means[:, 1:]).pow(2).mean()
            out["loss_overshoot"] = self.overshoot * err / means.var((0, 1)).mean().clamp_min(
                1e-8)
        if self.proprio > 0:
            target = (proprio_readings(tensordict, self.proprio_keys).to(latent.dtype)
                      - self.proprio_mean) / self.proprio_std
            err = (self.model.proprio_net(latent) - target).pow(2).sum(-1)  # [B, T]
            out["loss_proprio"] = self.proprio * 0.5 * err.mean()
        if self.inverse_dynamics > 0:
            pred = self.model.inverse_net(torch.cat([latent[:, :-1], latent[:, 1:]], -1))
            out["loss_inverse_dynamics"] = self.inverse_dynamics * (pred - action).pow(2).mean()
        return TensorDict({
            **out,
            "loss_reconstruction": loss_rec,
            "loss_kl_init": loss_kl_init,
            "loss_kl_dynamics": loss_kl_dyn,
            "elbo": elbo.detach(),
            "kl_init": kl_init.mean().detach(),
            "kl_dynamics": kl_dyn.mean().detach(),
            "recon_mse": sq.mean().detach(),
        }, batch_size=[])

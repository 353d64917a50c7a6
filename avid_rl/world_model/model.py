"""The structured latent variable model of AVID §III-B (after SOLAR / SLAC).

Generative model: ``p(s_1) = N(0, I)``, ``p(s_{t+1} | s_t, a_t) = N(mu(s_t, a_t),
diag Sigma(s_t, a_t))`` with MLPs for ``mu`` and ``Sigma``, and a conv decoder
``p(o_t | s_t)``. Variational family: mean field, ``q(s_{1:T}; o_{1:T}) = prod_t q(s_t; o_t)``
with a conv encoder. The three networks are wrapped as ``TensorDictModule``s for the ELBO
loss (:mod:`avid_rl.world_model.loss`); the methods ``encode`` / ``decode`` / ``dynamics`` /
``transition`` are the plain-tensor API the planner, transforms and classifiers use.

Pixels are uint8 ``[..., H, W, 3]`` outside; inside the networks images are float CHW in
[0, 1] (``decode`` returns that range, unclamped: it is the Gaussian mean).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F
from tensordict.nn import TensorDictModule
from torch import nn

from avid_rl import keys

# Keys the world model's TensorDictModules write (internal to the world model and its loss).
POST_LOC = "post_loc"  # q(s_t | o_t) mean  [B, T, D]
POST_SCALE = "post_scale"  # q(s_t | o_t) std [B, T, D]
RECON = "reconstruction"  # decoder mean, float [B, T, 3, H, W] in [0, 1]
PRIOR_LOC = "prior_loc"  # p(s_{t+1} | s_t, a_t) mean
PRIOR_SCALE = "prior_scale"  # p(s_{t+1} | s_t, a_t) std


def pixels_to_float(pixels: torch.Tensor) -> torch.Tensor:
    """uint8 ``[..., H, W, 3]`` -> float ``[..., 3, H, W]`` in [0, 1]."""
    if pixels.dtype != torch.uint8:
        raise TypeError(f"pixels must be uint8 [..., H, W, 3], got dtype {pixels.dtype}")
    if pixels.ndim < 3 or pixels.shape[-1] != 3:
        raise ValueError(f"pixels must be [..., H, W, 3], got shape {tuple(pixels.shape)}")
    return pixels.movedim(-1, -3).float().div_(255.0)


def float_to_pixels(image: torch.Tensor) -> torch.Tensor:
    """float ``[..., 3, H, W]`` in [0, 1] -> uint8 ``[..., H, W, 3]`` (clamped)."""
    return image.detach().clamp(0, 1).mul(255).round().to(torch.uint8).movedim(-3, -1)


def _scale(raw: torch.Tensor, min_std: float) -> torch.Tensor:
    return F.softplus(raw) + min_std


class ConvEncoder(nn.Module):
    """q(s_t | o_t): stride-2 convs down to 4×4, then a linear head to (mean, std).

    ``coord_channels`` appends two input channels holding each pixel's x and y in [-1, 1]
    (CoordConv, Liu et al. 2018): convolutions are translation-equivariant, so without them
    where something is must be recovered from the 4×4 grid and the linear head alone.
    """

    def __init__(self, latent_dim: int, image_size: int, channels: int, min_std: float,
                 coord_channels: bool = False) -> None:
        super().__init__()
        n_down = _num_down(image_size)
        layers: list[nn.Module] = []
        c_in = 5 if coord_channels else 3
        grid = torch.linspace(-1.0, 1.0, image_size)
        self.register_buffer(
            "coords", torch.stack(torch.meshgrid(grid, grid, indexing="xy")) if coord_channels
            else None, persistent=False)
        for i in range(n_down):
            c_out = channels * 2 ** min(i, 3)
            layers += [nn.Conv2d(c_in, c_out, 4, 2, 1), nn.SiLU()]
            c_in = c_out
        self.conv = nn.Sequential(*layers)
        self.head = nn.Linear(c_in * 16, 2 * latent_dim)
        self.min_std = min_std

    def forward(self, pixels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = pixels_to_float(pixels)
        batch = x.shape[:-3]
        x = x.reshape(-1, *x.shape[-3:]) - 0.5
        if self.coords is not None:
            x = torch.cat([x, self.coords.expand(len(x), -1, -1, -1)], dim=1)
        h = self.conv(x).flatten(1)
        loc, raw = self.head(h).chunk(2, dim=-1)
        return loc.reshape(*batch, -1), _scale(raw, self.min_std).reshape(*batch, -1)


class SpatialSoftmaxEncoder(nn.Module):
    """q(s_t | o_t) from feature points: convs to a 16×16 map, a spatial softmax per channel.

    Each channel's softmax over the map gives an expected image position (x, y), as in
    deep spatial autoencoders (Finn et al. 2016): where small things are (the finger
    sleeves, the cup) survives as coordinates instead of being averaged into a 4×4 grid.
    The 2 × ``keypoints`` coordinates go through an MLP head to (mean, std).
    """

    def __init__(self, latent_dim: int, image_size: int, channels: int, min_std: float,
                 keypoints: int = 32) -> None:
        super().__init__()
        n_down = max(1, _num_down(image_size) - 2)  # 64 -> 16 (stride-2 convs)
        layers: list[nn.Module] = []
        c_in = 3
        for i in range(n_down):
            c_out = channels * 2 ** min(i, 3)
            layers += [nn.Conv2d(c_in, c_out, 4, 2, 1), nn.SiLU(),
                       nn.Conv2d(c_out, c_out, 3, 1, 1), nn.SiLU()]
            c_in = c_out
        layers.append(nn.Conv2d(c_in, keypoints, 1))
        self.conv = nn.Sequential(*layers)
        side = image_size // 2 ** n_down
        grid = torch.linspace(-1.0, 1.0, side)
        self.register_buffer("grid_x", grid.repeat(side), persistent=False)
        self.register_buffer("grid_y", grid.repeat_interleave(side), persistent=False)
        self.temperature = nn.Parameter(torch.zeros(()))  # log of the softmax's inverse temp.
        self.head = _mlp(2 * keypoints, [256], 2 * latent_dim, "silu")
        self.min_std = min_std

    def forward(self, pixels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = pixels_to_float(pixels)
        batch = x.shape[:-3]
        h = self.conv(x.reshape(-1, *x.shape[-3:]) - 0.5).flatten(2)  # [N, K, side²]
        attn = torch.softmax(h * self.temperature.exp(), dim=-1)
        points = torch.cat([attn @ self.grid_x, attn @ self.grid_y], dim=-1)  # [N, 2K]
        loc, raw = self.head(points).chunk(2, dim=-1)
        return loc.reshape(*batch, -1), _scale(raw, self.min_std).reshape(*batch, -1)


ENCODERS = ("conv", "spatial_softmax")


class ConvDecoder(nn.Module):
    """p(o_t | s_t): linear to 4×4 features, transposed convs up to the image size."""

    def __init__(self, latent_dim: int, image_size: int, channels: int) -> None:
        super().__init__()
        n_up = _num_down(image_size)
        widths = [channels * 2 ** min(i, 3) for i in range(n_up)][::-1]
        self.c0 = widths[0]
        self.fc = nn.Linear(latent_dim, self.c0 * 16)
        layers: list[nn.Module] = []
        for i in range(n_up):
            c_out = widths[i + 1] if i + 1 < n_up else 3
            layers.append(nn.ConvTranspose2d(widths[i], c_out, 4, 2, 1))
            if i + 1 < n_up:
                layers.append(nn.SiLU())
        self.deconv = nn.Sequential(*layers)

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        batch = latent.shape[:-1]
        h = self.fc(latent.reshape(-1, latent.shape[-1])).reshape(-1, self.c0, 4, 4)
        img = self.deconv(F.silu(h)) + 0.5
        return img.reshape(*batch, *img.shape[-3:])


class GaussianDynamics(nn.Module):
    """p(s_{t+1} | s_t, a_t) = N(mu, diag sigma^2); two MLP heads (mu and Sigma).

    The activation defaults to ReLU: it is the cheapest in the planner's inner loop
    (ELU's ``expm1`` cost about half as much as the matmuls on CPU).
    ``residual=True`` parameterises ``mu(s, a) = s + f(s, a)``, which keeps an untrained
    model near the identity; it is still a learned function of (s, a) as in the paper.
    """

    def __init__(self, latent_dim: int, action_dim: int, hidden: Sequence[int],
                 min_std: float, residual: bool, activation: str = "relu") -> None:
        super().__init__()
        self.latent_dim, self.action_dim, self.residual, self.min_std = (
            latent_dim, action_dim, residual, min_std)
        self.activation = activation
        self.mean_net = _mlp(latent_dim + action_dim, hidden, latent_dim, activation)
        self.std_net = _mlp(latent_dim + action_dim, hidden, latent_dim, activation)

    def forward(self, latent: torch.Tensor, action: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([latent, action], dim=-1)
        mu = self.mean_net(x)
        if self.residual:
            mu = latent + mu
        return mu, _scale(self.std_net(x), self.min_std)


ACTIVATIONS = {"relu": nn.ReLU, "elu": nn.ELU, "silu": nn.SiLU}


PROPRIO_HEADS = ("mlp", "latent")


class LatentSlice(nn.Module):
    """The first ``k`` coordinates of the latent: the ``latent`` proprio head."""

    def __init__(self, k: int) -> None:
        super().__init__()
        self.out_features = int(k)

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        return latent[..., :self.out_features]


def _mlp(d_in: int, hidden: Sequence[int], d_out: int, activation: str = "relu") -> nn.Sequential:
    if activation not in ACTIVATIONS:
        raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(d_in, h), ACTIVATIONS[activation]()]
        d_in = h
    layers.append(nn.Linear(d_in, d_out))
    return nn.Sequential(*layers)


def _num_down(image_size: int) -> int:
    if image_size < 16 or image_size & (image_size - 1):
        raise ValueError(f"image_size must be a power of two >= 16, got {image_size}")
    return image_size.bit_length() - 1 - 2  # down to 4×4


class WorldModel(nn.Module):
    """Encoder, decoder and Gaussian latent dynamics; see the module docstring.

    Attributes ``encoder``, ``decoder``, ``dynamics_module`` are ``TensorDictModule``s
    (keys: ``pixels -> post_loc, post_scale``; ``latent -> reconstruction``;
    ``latent, action -> prior_loc, prior_scale``). ``config`` holds the constructor
    arguments so a checkpoint can rebuild the model.
    """

    def __init__(self, latent_dim: int = 32, action_dim: int = 4, image_size: int = 64,
                 channels: int = 32, dynamics_hidden: Sequence[int] = (256, 256),
                 min_std: float = 1e-3, residual_dynamics: bool = True,
                 dynamics_activation: str = "relu", encoder: str = "conv",
                 keypoints: int = 32, coord_channels: bool = False,
                 inverse_head: bool = False, proprio_dim: int = 0,
                 proprio_head: str = "mlp", ensemble: int = 0) -> None:
        super().__init__()
        if latent_dim < 1 or action_dim < 1:
            raise ValueError("latent_dim and action_dim must be >= 1, "
                             f"got {latent_dim}, {action_dim}")
        if encoder not in ENCODERS:
            raise ValueError(f"unknown encoder {encoder!r}; valid encoders: {', '.join(ENCODERS)}")
        self.config: dict[str, Any] = dict(
            latent_dim=int(latent_dim), action_dim=int(action_dim), image_size=int(image_size),
            channels=int(channels), dynamics_hidden=[int(h) for h in dynamics_hidden],
            min_std=float(min_std), residual_dynamics=bool(residual_dynamics),
            dynamics_activation=str(dynamics_activation), encoder=str(encoder),
            keypoints=int(keypoints), coord_channels=bool(coord_channels),
            inverse_head=bool(inverse_head))
        if proprio_dim < 0:
            raise ValueError(f"proprio_dim must be >= 0, got {proprio_dim}")
        if proprio_dim:  # absent at 0, so checkpoints from before the option still match
            self.config["proprio_dim"] = int(proprio_dim)
        if proprio_head not in PROPRIO_HEADS:
            raise ValueError(f"unknown proprio_head {proprio_head!r}; valid heads: "
                             f"{', '.join(PROPRIO_HEADS)}")
        if proprio_head == "latent":
            if not 0 < proprio_dim <= latent_dim:
                raise ValueError(f"proprio_head='latent' ties the first proprio_dim latent "
                                 f"coordinates to the readings: needs 0 < proprio_dim <= "
                                 f"latent_dim ({latent_dim}), got {proprio_dim}")
            self.config["proprio_head"] = "latent"  # absent for mlp, as above
        if isinstance(ensemble, bool) or not isinstance(ensemble, int) or ensemble < 0:
            raise ValueError(f"ensemble must be an int >= 0 (extra mean-dynamics heads; 0 = "
                             f"none), got {ensemble!r}")
        if ensemble:  # absent at 0, as proprio_dim
            self.config["ensemble"] = int(ensemble)
        self.latent_dim, self.action_dim, self.image_size = latent_dim, action_dim, image_size
        self.encoder_net = (
            ConvEncoder(latent_dim, image_size, channels, min_std, coord_channels)
            if encoder == "conv"
            else SpatialSoftmaxEncoder(latent_dim, image_size, channels, min_std, keypoints))
        self.decoder_net = ConvDecoder(latent_dim, image_size, channels)
        # a_t from (s_t, s_{t+1}): trained only through the loss's ``inverse_dynamics`` term,
        # which asks the latent to keep what the robot's own actions change (e.g. the grip)
        self.inverse_net = (_mlp(2 * latent_dim, list(dynamics_hidden), action_dim,
                                 dynamics_activation) if inverse_head else None)
        # the robot's own sensor readings (keys.PROPRIO) from s_t: trained only through the
        # loss's ``proprio`` term, which asks the latent to keep the tcp and the grip
        # (``latent``: the readings are the first proprio_dim coordinates of s_t themselves,
        # so the latent cannot spread them thin; the planner and classifiers see them)
        self.proprio_net = (None if not proprio_dim
                            else LatentSlice(proprio_dim) if proprio_head == "latent"
                            else _mlp(latent_dim, [128], proprio_dim, dynamics_activation))
        self.dynamics_net = GaussianDynamics(latent_dim, action_dim, list(dynamics_hidden),
                                             min_std, residual_dynamics, dynamics_activation)
        # members 1..K of an ensemble of mean dynamics beside dynamics_net's (member 0), each
        # from its own initialisation, fitted by the refit on a bootstrap of its windows
        # (train.refit_mean_dynamics): where they disagree the data did not pin the model
        # down, which a planner can avoid (``LatentCEM(ensemble_pessimism=...)``)
        self.dynamics_members = nn.ModuleList(
            _mlp(latent_dim + action_dim, list(dynamics_hidden), latent_dim, dynamics_activation)
            for _ in range(int(ensemble)))
        self.encoder = TensorDictModule(self.encoder_net, in_keys=[keys.PIXELS],
                                        out_keys=[POST_LOC, POST_SCALE])
        self.decoder = TensorDictModule(self.decoder_net, in_keys=[keys.LATENT], out_keys=[RECON])
        self.dynamics_module = TensorDictModule(self.dynamics_net,
                                                in_keys=[keys.LATENT, keys.ACTION],
                                                out_keys=[PRIOR_LOC, PRIOR_SCALE])

    def _check_image(self, pixels: torch.Tensor) -> None:
        if pixels.ndim < 3 or tuple(pixels.shape[-3:]) != (self.image_size, self.image_size, 3):
            raise ValueError(f"pixels must be [..., {self.image_size}, {self.image_size}, 3], "
                             f"got shape {tuple(pixels.shape)}")

    def encode(self, pixels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """q(s | o): (mean, std), each ``[..., D]``, from uint8 pixels ``[..., H, W, 3]``."""
        self._check_image(pixels)
        return self.encoder_net(pixels)

    def decode(self, latent: torch.Tensor) -> torch.Tensor:
        """Decoder mean, float ``[..., 3, H, W]`` in [0, 1] (unclamped)."""
        return self.decoder_net(latent)

    def decode_pixels(self, latent: torch.Tensor) -> torch.Tensor:
        """Decoded image as uint8 ``[..., H, W, 3]`` (for pictures)."""
        return float_to_pixels(self.decode(latent))

    def dynamics(self, latent: torch.Tensor, action: torch.Tensor
                 ) -> tuple[torch.Tensor, torch.Tensor]:
        """p(s_{t+1} | s_t, a_t): (mean, std), each ``[..., D]``."""
        if action.shape[-1] != self.action_dim:
            raise ValueError(f"action must be [..., {self.action_dim}], got {tuple(action.shape)}")
        return self.dynamics_net(latent, action)

    def transition(self, latent: torch.Tensor, action: torch.Tensor, member: int = 0
                   ) -> torch.Tensor:
        """Mean next latent (only the mean head runs): the planner's rollout step; under
        ensemble ``member`` k (0: the ELBO's own head, 1..K: ``dynamics_members``)."""
        mu = self.mean_net(member)(torch.cat([latent, action], dim=-1))
        return latent + mu if self.dynamics_net.residual else mu

    @property
    def num_members(self) -> int:
        """Mean-dynamics heads: 1 + the ensemble's extra members."""
        return 1 + len(self.dynamics_members)

    def mean_net(self, member: int = 0) -> nn.Sequential:
        """The MLP of mean-dynamics head ``member`` (0: ``dynamics_net.mean_net``)."""
        if not 0 <= member < self.num_members:
            raise ValueError(f"member {member} is not one of this model's {self.num_members} "
                             f"mean-dynamics heads")
        return self.dynamics_net.mean_net if member == 0 else self.dynamics_members[member - 1]

    @torch.no_grad()
    def open_loop(self, pixels0: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Latent means ``[..., k+1, D]``: encode ``pixels0`` then roll ``actions [..., k, A]``."""
        z = self.encode(pixels0)[0]
        out = [z]
        for t in range(actions.shape[-2]):
            z = self.transition(z, actions[..., t, :])
            out.append(z)
        return torch.stack(out, dim=-2)

"""CycleGAN networks (Zhu et al., 2017) sized for 64x64 images.

The generator is the ResNet generator of the CycleGAN paper (reflection-padded 7x7 stem,
two stride-2 downsamplings, ``n_blocks`` residual blocks, two transposed-conv upsamplings,
tanh); the discriminator is the ``n_layers`` PatchGAN. Both are fully convolutional, so the
same weights run on any image size divisible by 4. :class:`CycleGAN` holds the four networks
and, as an ``nn.Module``, maps uint8 ``[B, H, W, 3]`` human images to uint8 robot images
(the contract of ``build_translator``); the float conversion happens only inside.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn


def _norm(kind: str, channels: int) -> nn.Module:
    if kind == "instance":
        return nn.InstanceNorm2d(channels, affine=False, track_running_stats=False)
    if kind == "batch":
        return nn.BatchNorm2d(channels)
    if kind == "none":
        return nn.Identity()
    raise ValueError(f"unknown norm {kind!r}; expected 'instance', 'batch' or 'none'")


class ResnetBlock(nn.Module):
    """Two 3x3 reflection-padded convolutions with a skip connection."""

    def __init__(self, channels: int, norm: str = "instance") -> None:
        super().__init__()
        self.block = nn.Sequential(
            nn.ReflectionPad2d(1),
            nn.Conv2d(channels, channels, 3, bias=norm == "instance"),
            _norm(norm, channels),
            nn.ReLU(True),
            nn.ReflectionPad2d(1),
            nn.Conv2d(channels, channels, 3, bias=norm == "instance"),
            _norm(norm, channels),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.block(x)


class ResnetGenerator(nn.Module):
    """CycleGAN ResNet generator: float ``[B, 3, H, W]`` in [-1, 1] to the same."""

    def __init__(self, in_channels: int = 3, out_channels: int = 3, ngf: int = 64,
                 n_blocks: int = 6, n_downsampling: int = 2, norm: str = "instance") -> None:
        super().__init__()
        if n_blocks < 0 or ngf < 1 or n_downsampling < 0:
            raise ValueError(f"bad generator size ngf={ngf} n_blocks={n_blocks} "
                             f"n_downsampling={n_downsampling}")
        bias = norm == "instance"
        layers: list[nn.Module] = [
            nn.ReflectionPad2d(3), nn.Conv2d(in_channels, ngf, 7, bias=bias), _norm(norm, ngf),
            nn.ReLU(True),
        ]
        ch = ngf
        for _ in range(n_downsampling):
            layers += [nn.Conv2d(ch, ch * 2, 3, stride=2, padding=1, bias=bias),
                       _norm(norm, ch * 2), nn.ReLU(True)]
            ch *= 2
        layers += [ResnetBlock(ch, norm) for _ in range(n_blocks)]
        for _ in range(n_downsampling):
            layers += [nn.ConvTranspose2d(ch, ch // 2, 3, stride=2, padding=1, output_padding=1,
                                          bias=bias),
                       _norm(norm, ch // 2), nn.ReLU(True)]
            ch //= 2
        layers += [nn.ReflectionPad2d(3), nn.Conv2d(ch, out_channels, 7), nn.Tanh()]
        self.model = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model(x)


class PatchDiscriminator(nn.Module):
    """PatchGAN discriminator: one real/fake score per overlapping image patch."""

    def __init__(self, in_channels: int = 3, ndf: int = 64, n_layers: int = 3,
                 norm: str = "instance") -> None:
        super().__init__()
        if n_layers < 1 or ndf < 1:
            raise ValueError(f"bad discriminator size ndf={ndf} n_layers={n_layers}")
        bias = norm == "instance"
        layers: list[nn.Module] = [nn.Conv2d(in_channels, ndf, 4, stride=2, padding=1),
                                   nn.LeakyReLU(0.2, True)]
        mult = 1
        for n in range(1, n_layers):
            prev, mult = mult, min(2 ** n, 8)
            layers += [nn.Conv2d(ndf * prev, ndf * mult, 4, stride=2, padding=1, bias=bias),
                       _norm(norm, ndf * mult), nn.LeakyReLU(0.2, True)]
        prev, mult = mult, min(2 ** n_layers, 8)
        layers += [nn.Conv2d(ndf * prev, ndf * mult, 4, stride=1, padding=1, bias=bias),
                   _norm(norm, ndf * mult), nn.LeakyReLU(0.2, True),
                   nn.Conv2d(ndf * mult, 1, 4, stride=1, padding=1)]
        self.model = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model(x)


class ImagePool:
    """History of generated images (Shrivastava et al.) fed to the discriminators.

    With probability 1/2 a query returns a stored older fake and stores the new one in its
    place, so the discriminator does not chase only the generator's latest output.
    """

    def __init__(self, pool_size: int = 50, generator: torch.Generator | None = None) -> None:
        self.pool_size = int(pool_size)
        self.images: list[torch.Tensor] = []
        self.generator = generator or torch.Generator().manual_seed(0)

    def query(self, images: torch.Tensor) -> torch.Tensor:
        if self.pool_size <= 0:
            return images
        out = []
        for image in images.detach():
            image = image.unsqueeze(0)
            if len(self.images) < self.pool_size:
                self.images.append(image.clone())
                out.append(image)
            elif torch.rand((), generator=self.generator).item() > 0.5:
                idx = int(torch.randint(self.pool_size, (), generator=self.generator))
                out.append(self.images[idx].clone())
                self.images[idx] = image.clone()
            else:
                out.append(image)
        return torch.cat(out, 0)

    def state_dict(self) -> dict[str, Any]:
        """Pool contents as one tensor (or an empty one), loadable with weights_only=True."""
        stacked = torch.cat(self.images, 0) if self.images else torch.empty(0)
        return {"images": stacked.cpu(), "pool_size": self.pool_size}

    def load_state_dict(self, state: dict[str, Any], device: torch.device | str = "cpu") -> None:
        images = state["images"].to(device)
        self.images = [img.unsqueeze(0) for img in images] if images.numel() else []


def to_float(pixels: torch.Tensor) -> torch.Tensor:
    """uint8 ``[..., H, W, 3]`` to float ``[..., 3, H, W]`` in [-1, 1]."""
    if pixels.dtype != torch.uint8:
        raise TypeError(f"pixels must be uint8 [..., H, W, 3], got {pixels.dtype}")
    if pixels.shape[-1] != 3:
        raise ValueError(f"pixels must have 3 channels last, got shape {tuple(pixels.shape)}")
    return pixels.movedim(-1, -3).float().div(127.5).sub(1.0)


def to_uint8(images: torch.Tensor) -> torch.Tensor:
    """float ``[..., 3, H, W]`` in [-1, 1] back to uint8 ``[..., H, W, 3]``."""
    return images.float().add(1.0).mul(127.5).round().clamp(0, 255).to(torch.uint8) \
        .movedim(-3, -1).contiguous()


class CycleGAN(nn.Module):
    """The four CycleGAN networks; ``forward`` translates uint8 human images to robot images.

    ``G`` maps human (X) to robot (Y), ``F`` maps back, ``D_X``/``D_Y`` judge each domain.
    ``config`` holds the constructor arguments so checkpoints can rebuild the module.
    """

    def __init__(self, ngf: int = 32, ndf: int = 32, n_blocks: int = 3, n_layers_d: int = 3,
                 n_downsampling: int = 2, norm: str = "instance", image_size: int = 64,
                 chunk_size: int = 256) -> None:
        super().__init__()
        if image_size % (2 ** n_downsampling):
            raise ValueError(f"image_size {image_size} must be divisible by 2**n_downsampling")
        self.config = dict(ngf=int(ngf), ndf=int(ndf), n_blocks=int(n_blocks),
                           n_layers_d=int(n_layers_d), n_downsampling=int(n_downsampling),
                           norm=str(norm), image_size=int(image_size), chunk_size=int(chunk_size))
        gen = dict(ngf=ngf, n_blocks=n_blocks, n_downsampling=n_downsampling, norm=norm)
        self.G = ResnetGenerator(**gen)
        self.F = ResnetGenerator(**gen)
        self.D_X = PatchDiscriminator(ndf=ndf, n_layers=n_layers_d, norm=norm)
        self.D_Y = PatchDiscriminator(ndf=ndf, n_layers=n_layers_d, norm=norm)
        self.image_size = int(image_size)
        self.chunk_size = int(chunk_size)

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    @torch.no_grad()
    def translate(self, pixels: torch.Tensor, direction: str = "human_to_robot") -> torch.Tensor:
        """uint8 ``[..., H, W, 3]`` through G (or F for ``robot_to_human``), in chunks, no grad."""
        net = {"human_to_robot": self.G, "robot_to_human": self.F}.get(direction)
        if net is None:
            raise ValueError(f"unknown direction {direction!r}")
        lead, hwc = pixels.shape[:-3], pixels.shape[-3:]
        flat = pixels.reshape(-1, *hwc)
        out_device = pixels.device
        outs = []
        for chunk in flat.split(max(1, self.chunk_size)):
            outs.append(to_uint8(net(to_float(chunk.to(self.device)))).to(out_device))
        if not outs:
            return pixels.clone()
        return torch.cat(outs, 0).reshape(*lead, *hwc)

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        return self.translate(pixels)

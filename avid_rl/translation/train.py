"""CycleGAN training: human images (X) vs random robot images (Y), unpaired.

The objective is the CycleGAN paper's: LSGAN adversarial losses for ``G: X->Y`` and
``F: Y->X``, cycle consistency ``lambda_cycle * (|F(G(x)) - x| + |G(F(y)) - y|)`` and an
identity term ``lambda_identity * lambda_cycle * (|G(y) - y| + |F(x) - x|)``, discriminators fed
from a 50-image history pool, Adam(2e-4, betas=(0.5, 0.999)) and a learning rate that is
constant until ``decay_start`` and then decays linearly to zero at ``epochs``.

Our datasets are small (the paper: 900 + 500 human images), so batches are augmented with
random shifts (pad then crop) and small brightness/contrast jitter; flips are off by
default because they would mirror the scene layout.

``train_cyclegan`` writes into ``out_dir``: ``checkpoint.pt`` (every epoch, atomically),
``samples/epoch_XXX.png`` (rows: human | translated | reconstructed) and the loss scalars
(``cyclegan/loss_G``, ... through a TorchRL logger; by default a ``CSVLogger`` writing
``cyclegan/scalars/cyclegan/*.csv``). Rerunning with the same ``out_dir`` resumes after the
last finished epoch.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torch import nn
from tqdm.auto import tqdm

from avid_rl import keys
from avid_rl.files import CHECKPOINT, save_checkpoint, save_figure
from avid_rl.images import random_shift
from avid_rl.translation.networks import CycleGAN, ImagePool, to_float, to_uint8

CHECKPOINT_FORMAT = 1

DEFAULT_BUILD: dict[str, Any] = {
    "_target_": "avid_rl.translation.networks.CycleGAN",
    "ngf": 32, "ndf": 32, "n_blocks": 3, "n_layers_d": 3, "n_downsampling": 2,
    "norm": "instance", "image_size": 64,
}

DEFAULT_TRAIN: dict[str, Any] = {
    "epochs": 20,
    "decay_start": 10,          # epochs at constant LR before the linear decay to 0 (<= epochs)
    "steps_per_epoch": 100,     # null: one pass over the larger domain
    "batch_size": 8,
    "lr": 2e-4,
    "betas": [0.5, 0.999],
    "lambda_cycle": 10.0,
    "lambda_identity": 0.5,     # relative to lambda_cycle (CycleGAN's convention)
    "pool_size": 50,
    "augmentation": {"shift": 4, "brightness": 0.05, "contrast": 0.05, "hflip": False},
    "channels_last": True,
    "bf16": "auto",             # bf16 autocast: true | false | auto (on where the CPU/GPU has
                                # native bf16, e.g. AMX); ~6x faster here, see bench_cyclegan.py
    "seed": 0,
    "log_every": 10,
    "sample_count": 8,
}


class NonFiniteLossError(FloatingPointError):
    """Raised when a CycleGAN loss becomes NaN or infinite; the last good checkpoint is kept."""


def _to_plain(cfg: Any) -> Any:
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf

        if isinstance(cfg, DictConfig | ListConfig):
            return OmegaConf.to_container(cfg, resolve=True)
    except ImportError:  # pragma: no cover - omegaconf is a dependency
        pass
    if isinstance(cfg, Mapping):
        return {str(k): _to_plain(v) for k, v in cfg.items()}
    if isinstance(cfg, list | tuple):
        return [_to_plain(v) for v in cfg]
    return cfg


def _merge(defaults: dict[str, Any], given: Mapping[str, Any] | None, where: str) -> dict[str, Any]:
    out = dict(defaults)
    for k, v in (given or {}).items():
        if k not in defaults:
            raise ValueError(f"unknown {where} option {k!r}; known: {sorted(defaults)}")
        if isinstance(defaults[k], dict) and isinstance(v, Mapping):
            out[k] = _merge(defaults[k], v, f"{where}.{k}")
        else:
            out[k] = v
    return out


def resolve_config(cfg: Any) -> dict[str, Any]:
    """Fill a translator config (``{"build": ..., "train": ...}``) with the defaults above."""
    cfg = _to_plain(cfg) or {}
    if not isinstance(cfg, dict):
        raise ValueError(f"translator config must be a mapping, got {type(cfg).__name__}")
    build = _merge(DEFAULT_BUILD, cfg.get("build"), "build")
    train = _merge(DEFAULT_TRAIN, cfg.get("train"), "train")
    if train["epochs"] < 1 or train["batch_size"] < 1:
        raise ValueError(f"epochs and batch_size must be >= 1, got {train['epochs']}, "
                         f"{train['batch_size']}")
    if train["decay_start"] < 0:
        raise ValueError(f"decay_start must be >= 0, got {train['decay_start']}")
    # fewer epochs than decay_start (e.g. a smoke run): constant LR throughout
    train["decay_start"] = min(int(train["decay_start"]), int(train["epochs"]))
    return {"name": cfg.get("name", "cyclegan"), "build": build, "train": train}


def build_cyclegan(build: Mapping[str, Any]) -> CycleGAN:
    """A CycleGAN from a ``build`` mapping (``_target_`` optional, must name CycleGAN)."""
    kwargs = {k: v for k, v in build.items() if k != "_target_"}
    target = build.get("_target_", DEFAULT_BUILD["_target_"])
    if target.rsplit(".", 1)[-1] != "CycleGAN":
        raise ValueError(f"build._target_ {target!r} is not a CycleGAN")
    return CycleGAN(**kwargs)


def as_pixels(data: Any, name: str) -> torch.Tensor:
    """uint8 ``[N, H, W, 3]`` from a tensor, a frame TensorDict, a FrameDataset or a path."""
    if isinstance(data, str | os.PathLike):
        from avid_rl.data.storage import load_frames

        data = load_frames(data)[0]
    if hasattr(data, "frames") and isinstance(data.frames, TensorDictBase):
        data = data.frames
    if isinstance(data, TensorDictBase):
        data = data.get(keys.PIXELS)
    if not isinstance(data, torch.Tensor):
        raise TypeError(f"{name}: expected uint8 images, a frame TensorDict or a dataset path, "
                        f"got {type(data).__name__}")
    if data.dtype != torch.uint8 or data.ndim != 4 or data.shape[-1] != 3:
        raise ValueError(f"{name}: expected uint8 [N, H, W, 3], got {data.dtype} "
                         f"{tuple(data.shape)}")
    if data.shape[0] == 0:
        raise ValueError(f"{name}: no images")
    return data


def augment(x: torch.Tensor, aug: Mapping[str, Any], generator: torch.Generator) -> torch.Tensor:
    """Random shift (replicate-pad then crop), brightness/contrast jitter, optional h-flip.

    ``x`` is float ``[B, 3, H, W]`` in [-1, 1]; random draws come from ``generator`` so a
    resumed run continues the same stream.
    """
    b = x.shape[0]
    x = random_shift(x, int(aug.get("shift", 0)), generator)
    bright = float(aug.get("brightness", 0.0))
    if bright > 0:
        x = x + (torch.rand(b, 1, 1, 1, generator=generator) * 2 - 1).to(x) * 2 * bright
    contrast = float(aug.get("contrast", 0.0))
    if contrast > 0:
        factor = 1 + (torch.rand(b, 1, 1, 1, generator=generator) * 2 - 1).to(x) * contrast
        mean = x.mean(dim=(1, 2, 3), keepdim=True)
        x = (x - mean) * factor + mean
    if aug.get("hflip", False):
        flip = (torch.rand(b, generator=generator) < 0.5).to(x.device)
        x = torch.where(flip[:, None, None, None], x.flip(-1), x)
    return x.clamp(-1, 1)


def lsgan_loss(pred: torch.Tensor, real: bool) -> torch.Tensor:
    """Least-squares GAN loss against the all-ones (real) or all-zeros (fake) target."""
    pred = pred.float()
    return F.mse_loss(pred, torch.ones_like(pred) if real else torch.zeros_like(pred))


def bf16_enabled(flag: bool | str, device: torch.device) -> bool:
    """Resolve ``train.bf16``: "auto" turns autocast on only where bf16 is native."""
    if flag == "auto":
        if device.type == "cuda":
            return torch.cuda.is_bf16_supported()
        if device.type == "cpu":
            return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
        return False
    if isinstance(flag, bool):
        return flag
    raise ValueError(f"train.bf16 must be true, false or 'auto', got {flag!r}")


def _set_grad(nets: list[nn.Module], flag: bool) -> None:
    for net in nets:
        for p in net.parameters():
            p.requires_grad_(flag)


class CycleGANTrainer:
    """One optimisation step of CycleGAN at a time (used by ``train_cyclegan`` and the bench)."""

    def __init__(self, model: CycleGAN, train: Mapping[str, Any], device: torch.device) -> None:
        self.model, self.train, self.device = model, dict(train), device
        self.generator = torch.Generator().manual_seed(int(train["seed"]))
        g_params = list(model.G.parameters()) + list(model.F.parameters())
        d_params = list(model.D_X.parameters()) + list(model.D_Y.parameters())
        betas = tuple(train["betas"])
        self.opt_G = torch.optim.Adam(g_params, lr=train["lr"], betas=betas)
        self.opt_D = torch.optim.Adam(d_params, lr=train["lr"], betas=betas)
        epochs, start = int(train["epochs"]), int(train["decay_start"])

        def rule(epoch: int) -> float:
            return 1.0 - max(0, epoch - start) / float(epochs - start + 1)

        self.sched_G = torch.optim.lr_scheduler.LambdaLR(self.opt_G, rule)
        self.sched_D = torch.optim.lr_scheduler.LambdaLR(self.opt_D, rule)
        pool_gen = torch.Generator().manual_seed(int(train["seed"]) + 1)
        self.pool_X = ImagePool(train["pool_size"], pool_gen)
        self.pool_Y = ImagePool(train["pool_size"], pool_gen)
        self.memory_format = (torch.channels_last if train.get("channels_last")
                              else torch.contiguous_format)
        model.to(device=device, memory_format=self.memory_format)
        self.bf16 = bf16_enabled(train.get("bf16", False), device)

    def batch(self, pixels: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """Augmented float batch on the device from uint8 images at ``idx``."""
        x = to_float(pixels[idx]).to(self.device)
        x = augment(x, self.train["augmentation"], self.generator)
        return x.contiguous(memory_format=self.memory_format)

    def _autocast(self) -> torch.autocast:
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16)

    def step(self, real_x: torch.Tensor, real_y: torch.Tensor) -> dict[str, float]:
        """One generator and one discriminator update; raises on a non-finite loss."""
        m, t = self.model, self.train
        lam, lam_idt = float(t["lambda_cycle"]), float(t["lambda_identity"])
        _set_grad([m.D_X, m.D_Y], False)
        self.opt_G.zero_grad(set_to_none=True)
        with self._autocast():
            fake_y, fake_x = m.G(real_x), m.F(real_y)
            rec_x, rec_y = m.F(fake_y), m.G(fake_x)
            loss_gan_g = lsgan_loss(m.D_Y(fake_y), True)
            loss_gan_f = lsgan_loss(m.D_X(fake_x), True)
            loss_cycle = lam * (F.l1_loss(rec_x.float(), real_x) + F.l1_loss(rec_y.float(), real_y))
            if lam_idt > 0:
                idt_y, idt_x = m.G(real_y), m.F(real_x)
                loss_idt = lam * lam_idt * (F.l1_loss(idt_y.float(), real_y)
                                            + F.l1_loss(idt_x.float(), real_x))
            else:
                loss_idt = torch.zeros((), device=real_x.device)
            loss_g = loss_gan_g + loss_gan_f + loss_cycle + loss_idt
        self._check("loss_G", loss_g)
        loss_g.backward()
        self.opt_G.step()

        _set_grad([m.D_X, m.D_Y], True)
        self.opt_D.zero_grad(set_to_none=True)
        with self._autocast():
            pool_y = self.pool_Y.query(fake_y.detach().float())
            pool_x = self.pool_X.query(fake_x.detach().float())
            loss_d_y = 0.5 * (lsgan_loss(m.D_Y(real_y), True) + lsgan_loss(m.D_Y(pool_y), False))
            loss_d_x = 0.5 * (lsgan_loss(m.D_X(real_x), True) + lsgan_loss(m.D_X(pool_x), False))
            loss_d = loss_d_x + loss_d_y
        self._check("loss_D", loss_d)
        loss_d.backward()
        self.opt_D.step()
        out = {"loss_G": loss_g, "loss_G_gan": loss_gan_g + loss_gan_f, "loss_cycle": loss_cycle,
               "loss_identity": loss_idt, "loss_D": loss_d}
        return {k: float(v.detach().item()) for k, v in out.items()}

    @staticmethod
    def _check(name: str, value: torch.Tensor) -> None:
        if not torch.isfinite(value).all():
            raise NonFiniteLossError(f"{name} is {value.item()}")

    def state_dict(self) -> dict[str, Any]:
        return {
            "model": {k: v.detach().cpu().contiguous() for k, v in self.model.state_dict().items()},
            "opt_G": self.opt_G.state_dict(), "opt_D": self.opt_D.state_dict(),
            "sched_G": self.sched_G.state_dict(), "sched_D": self.sched_D.state_dict(),
            "pool_X": self.pool_X.state_dict(), "pool_Y": self.pool_Y.state_dict(),
            "rng": self.generator.get_state(), "pool_rng": self.pool_X.generator.get_state(),
            "torch_rng": torch.get_rng_state(),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.model.to(device=self.device, memory_format=self.memory_format)
        self.opt_G.load_state_dict(state["opt_G"])
        self.opt_D.load_state_dict(state["opt_D"])
        self.sched_G.load_state_dict(state["sched_G"])
        self.sched_D.load_state_dict(state["sched_D"])
        self.pool_X.load_state_dict(state["pool_X"], self.device)
        self.pool_Y.load_state_dict(state["pool_Y"], self.device)
        self.generator.set_state(state["rng"])
        self.pool_X.generator.set_state(state["pool_rng"])
        torch.set_rng_state(state["torch_rng"])


def load_translator(path: str | os.PathLike, device: str | torch.device = "cpu") -> CycleGAN:
    """A trained :class:`CycleGAN` (eval mode) from a checkpoint file or a training out_dir."""
    path = Path(path)
    if path.is_dir():
        path = path / CHECKPOINT
    if not path.is_file():
        raise FileNotFoundError(f"no CycleGAN checkpoint at {str(path)!r}")
    state = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(state, dict) or "model" not in state or "config" not in state:
        raise ValueError(f"{str(path)!r} is not a CycleGAN checkpoint (no model/config entries)")
    model = build_cyclegan(state["config"]["build"])
    model.load_state_dict(state["model"])
    return model.to(device).eval()


def save_sample_grid(model: CycleGAN, human: torch.Tensor, path: str | os.PathLike,
                     title: str = "") -> Path:
    """PNG with rows human | translated G(x) | reconstructed F(G(x))."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    translated = model.translate(human)
    recon = model.translate(translated, "robot_to_human")
    rows = [("human", human), ("translated", translated), ("reconstructed", recon)]
    n = human.shape[0]
    fig, axes = plt.subplots(3, n, figsize=(1.2 * n + 0.8, 3.8), squeeze=False)
    for r, (label, imgs) in enumerate(rows):
        for c in range(n):
            ax = axes[r][c]
            ax.imshow(imgs[c].cpu().numpy())
            ax.set_xticks([])
            ax.set_yticks([])
            if c == 0:
                ax.set_ylabel(label, fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=80)
    plt.close(fig)
    return path


def train_cyclegan(human: Any, robot: Any, cfg: Any = None, out_dir: str | os.PathLike = "cyclegan",
                   device: str | torch.device | None = None, progress: bool = True,
                   logger: Any = None) -> CycleGAN:
    """Train (or resume) a human->robot CycleGAN and return it in eval mode.

    Scalars (``cyclegan/loss_G``, ...) go to ``logger`` (a TorchRL logger; default a
    ``CSVLogger`` under ``out_dir``).

    ``human``/``robot`` are uint8 ``[N, 64, 64, 3]`` tensors, frame TensorDicts, FrameDatasets
    or dataset paths; ``cfg`` is the translator config (``{"build": ..., "train": ...}``, see
    ``conf/translator/cyclegan.yaml``; missing keys take the defaults of this module).
    A rerun with the same ``out_dir`` continues after the last saved epoch; asking for more
    epochs than were saved trains the rest, asking for as many returns the saved model.
    """
    full = resolve_config(cfg)
    build, train = full["build"], full["train"]
    human_px, robot_px = as_pixels(human, "human"), as_pixels(robot, "robot")
    size = int(build["image_size"])
    for name, px in (("human", human_px), ("robot", robot_px)):
        if tuple(px.shape[1:3]) != (size, size):
            raise ValueError(f"{name} images are {tuple(px.shape[1:3])}, the model expects "
                             f"{size}x{size} (build.image_size)")
    device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path = out_dir / CHECKPOINT

    torch.manual_seed(int(train["seed"]))
    model = build_cyclegan(build)
    trainer = CycleGANTrainer(model, train, device)
    start_epoch, step = 0, 0
    if ckpt_path.is_file():
        state = torch.load(ckpt_path, map_location="cpu", weights_only=True)
        saved_build = {k: v for k, v in state["config"]["build"].items() if k != "_target_"}
        now_build = {k: v for k, v in build.items() if k != "_target_"}
        if saved_build != now_build:
            raise ValueError(f"{str(ckpt_path)!r} holds a CycleGAN built with {saved_build}, "
                             f"but the config asks for {now_build}; use another out_dir")
        trainer.load_state_dict(state)
        start_epoch, step = int(state["epoch"]), int(state["step"])

    if logger is None:
        from torchrl.record.loggers import CSVLogger

        logger = CSVLogger(exp_name="cyclegan", log_dir=str(out_dir))
    epochs, bs = int(train["epochs"]), int(train["batch_size"])
    steps_per_epoch = train["steps_per_epoch"] or math.ceil(
        max(len(human_px), len(robot_px)) / bs)
    n_sample = min(int(train["sample_count"]), len(human_px))
    sample_idx = torch.linspace(0, len(human_px) - 1, n_sample).long()
    sample_human = human_px[sample_idx].clone()

    bar = tqdm(total=epochs * steps_per_epoch, initial=start_epoch * steps_per_epoch,
               desc="cyclegan", disable=not progress, dynamic_ncols=True)
    model.train()
    try:
        for epoch in range(start_epoch, epochs):
            for _ in range(steps_per_epoch):
                ix = torch.randint(len(human_px), (bs,), generator=trainer.generator)
                iy = torch.randint(len(robot_px), (bs,), generator=trainer.generator)
                try:
                    losses = trainer.step(trainer.batch(human_px, ix), trainer.batch(robot_px, iy))
                except NonFiniteLossError as err:
                    kept = (f"the last good checkpoint ({str(ckpt_path)!r}, after epoch "
                            f"{epoch}) is kept"
                            if ckpt_path.is_file() else "no checkpoint had been written yet")
                    raise NonFiniteLossError(
                        f"CycleGAN training diverged at epoch {epoch + 1}, step {step + 1}: {err}; "
                        f"{kept}. Lower train.lr or check the input images.") from err
                step += 1
                bar.update(1)
                if step % int(train["log_every"]) == 0 or step == 1:
                    for k, v in losses.items():
                        logger.log_scalar(f"cyclegan/{k}", v, step=step)
                    logger.log_scalar("cyclegan/lr", trainer.opt_G.param_groups[0]["lr"],
                                      step=step)
                    bar.set_postfix(G=f"{losses['loss_G']:.3f}", D=f"{losses['loss_D']:.3f}",
                                    ep=epoch + 1)
            trainer.sched_G.step()
            trainer.sched_D.step()
            model.eval()
            grid = out_dir / "samples" / f"epoch_{epoch + 1:03d}.png"
            save_sample_grid(model, sample_human, grid, title=f"epoch {epoch + 1}/{epochs}")
            model.train()
            state = trainer.state_dict()
            state.update(config={"name": full["name"], "build": build, "train": train},
                         epoch=epoch + 1, step=step, format=CHECKPOINT_FORMAT)
            save_checkpoint(state, ckpt_path)
    finally:
        bar.close()
    model.eval()
    return model.to(memory_format=torch.contiguous_format)


__all__ = ["CycleGANTrainer", "NonFiniteLossError", "load_translator", "resolve_config",
           "save_sample_grid", "train_cyclegan", "to_float", "to_uint8"]

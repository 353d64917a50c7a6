"""Training the world model on frame datasets: ELBO steps, checkpoints, pictures.

``train_world_model`` samples ``[B, T]`` sequences from ``FrameDataset.sequence_buffer``
(TorchRL ``SliceSampler``, slices never cross episodes), minimises the negative ELBO of
:class:`~avid_rl.world_model.loss.WorldModelLoss` with Adam, logs scalars through a TorchRL
logger (``CSVLogger`` under ``out_dir`` by default), writes an atomic, ``weights_only``
loadable checkpoint and resumes from it (step, optimizer, RNG), and draws PNGs of
reconstructions and of k-step open-loop predictions next to the true frames.

``refit_steps > 0`` (off by default: the paper's ELBO alone) adds a second, short fit after
the ELBO: :func:`refit_mean_dynamics` trains the mean head of the dynamics alone on the
frozen encoder's means, rolled open loop ``refit_horizon`` steps, the way the planner uses
it (measured: ``docs/diagnose.md``, "The world model's reach").
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDictBase  # noqa: E402
from torchrl.record.loggers import CSVLogger, Logger  # noqa: E402
from tqdm.auto import tqdm  # noqa: E402

from avid_rl import keys  # noqa: E402
from avid_rl.data.storage import FrameDataset, check_writable  # noqa: E402
from avid_rl.files import CHECKPOINT, save_checkpoint, save_figure
from avid_rl.world_model.loss import (  # noqa: E402
    WorldModelLoss,
    check_proprio_keys,
    median_frame,
    proprio_readings,
)
from avid_rl.world_model.model import WorldModel  # noqa: E402

DEFAULT_TRAIN: dict[str, Any] = dict(
    steps=1000, batch_size=16, seq_len=8, lr=6e-4, weight_decay=0.0, grad_clip=100.0,
    obs_std=0.1, free_nats=0.0, kl_balance=None, kl_scale=1.0, overshoot=0.0,
    inverse_dynamics=0.0, foreground_weight=0.0, proprio=0.0, proprio_keys=keys.PROPRIO,
    refit_steps=0, refit_horizon=8, refit_batch_size=128, refit_lr=6e-4, log_every=10,
    checkpoint_every=200, image_every=200, prediction_k=8, num_pictures=4, pictures=True, seed=0,
    resume=True, device="cpu",
)


def check_train_config(cfg: Mapping[str, Any] | None) -> dict[str, Any]:
    """``world_model.train`` merged over the defaults; ValueError on an unknown key or a bad
    refit setting (``validate_config`` calls it before anything is collected or trained)."""
    merged = dict(DEFAULT_TRAIN)
    if cfg is not None:
        unknown = set(cfg) - set(DEFAULT_TRAIN)
        if unknown:
            raise ValueError(f"unknown world_model.train keys: {sorted(unknown)}")
        merged.update(dict(cfg))
    for name in ("refit_steps", "refit_horizon", "refit_batch_size"):
        value = merged[name]
        if not isinstance(value, int) or isinstance(value, bool) or value < (
                0 if name == "refit_steps" else 1):
            raise ValueError(f"world_model.train.{name}={value!r}: must be a whole number "
                             f"{'>= 0 (0 = off)' if name == 'refit_steps' else '>= 1'}")
    if not float(merged["refit_lr"]) > 0:
        raise ValueError(f"world_model.train.refit_lr={merged['refit_lr']!r}: must be > 0")
    return merged


def save_world_model(model: WorldModel, path: str | os.PathLike, **extra: Any) -> Path:
    """Write ``{"model": state_dict, "model_config": ..., **extra}`` atomically."""
    state = {"model": model.state_dict(), "model_config": dict(model.config), **extra}
    return save_checkpoint(state, path)


def load_world_model(path: str | os.PathLike, map_location: str | torch.device = "cpu"
                     ) -> WorldModel:
    """Rebuild a :class:`WorldModel` from a checkpoint (``weights_only=True``)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no world-model checkpoint at {str(path)!r}")
    state = torch.load(path, map_location=map_location, weights_only=True)
    model = WorldModel(**state["model_config"])
    model.load_state_dict(state["model"])
    return model


def sample_sequences(buffer: Any, batch: int, seq_len: int) -> TensorDictBase:
    """One ``[batch, seq_len]`` draw from a SliceSampler buffer (flat slices reshaped)."""
    flat = buffer.sample()
    return flat.reshape(batch, seq_len)


def _check_dataset(dataset: FrameDataset, seq_len: int, model: WorldModel) -> None:
    if not isinstance(dataset, FrameDataset):
        raise TypeError(f"dataset must be a FrameDataset, got {type(dataset).__name__}")
    for key in (keys.PIXELS, keys.ACTION, keys.EPISODE):
        if key not in dataset.frames.keys():
            raise ValueError(f"dataset has no {key!r} frames (keys: {list(dataset.frames.keys())})")
    ep = dataset.frames.get(keys.EPISODE)
    _, counts = torch.unique_consecutive(ep, return_counts=True)
    if int(counts.max()) < seq_len:
        raise ValueError(f"no episode is as long as seq_len={seq_len} "
                         f"(longest {int(counts.max())})")
    size = dataset.frames.get(keys.PIXELS).shape[-2]
    if size != model.image_size:
        raise ValueError(f"dataset images are {size}px but the model expects {model.image_size}px")


def _proprio_stats(dataset: FrameDataset, c: Mapping[str, Any]) -> dict[str, torch.Tensor]:
    """Mean and std of the proprio readings over the training frames (empty when off)."""
    if float(c["proprio"]) <= 0:
        return {}
    names = tuple(c["proprio_keys"])
    check_proprio_keys(names)
    readings = proprio_readings(dataset.frames, names)
    return {"proprio_mean": readings.mean(0), "proprio_std": readings.std(0)}


def _picture_batch(dataset: FrameDataset, n: int, length: int, seed: int) -> TensorDictBase:
    """Fixed sequences (same ones every time) for the PNGs."""
    buf = dataset.sequence_buffer(length, n * length, generator=torch.Generator().manual_seed(seed))
    return sample_sequences(buf, n, length)


@torch.no_grad()
def save_reconstructions(model: WorldModel, seqs: TensorDictBase, path: str | os.PathLike) -> Path:
    """PNG: true frames (top of each pair) and their reconstructions (bottom)."""
    pixels = seqs.get(keys.PIXELS)  # [n, T, H, W, 3]
    recon = model.decode_pixels(model.encode(pixels)[0])
    rows = []
    for i in range(pixels.shape[0]):
        rows += [pixels[i], recon[i]]
    labels = [lab for i in range(pixels.shape[0]) for lab in (f"true {i}", f"recon {i}")]
    return _grid(rows, labels, path, "reconstructions (mean latent)")


@torch.no_grad()
def save_prediction_strips(model: WorldModel, seqs: TensorDictBase, path: str | os.PathLike
                           ) -> Path:
    """PNG: per sequence, true frames o_1..o_{k+1} above the decoded open-loop predictions.

    Column 0 is the reconstruction of o_1 (the start latent); column j > 0 is the decode of
    the latent reached after j predicted transitions under the recorded actions, with no
    further observations: blur or drift growing to the right is model error.
    """
    pixels = seqs.get(keys.PIXELS)
    actions = seqs.get(keys.ACTION)[:, :-1].float()
    latents = model.open_loop(pixels[:, 0], actions)
    pred = model.decode_pixels(latents)
    rows, labels = [], []
    for i in range(pixels.shape[0]):
        rows += [pixels[i], pred[i]]
        labels += [f"true {i}", f"pred {i}"]
    return _grid(rows, labels, path, "open-loop predictions (column j = j steps ahead)")


def _grid(rows: list[torch.Tensor], labels: list[str], path: str | os.PathLike, title: str
          ) -> Path:
    """One canvas (frames tiled with 2-px gaps) in a single matplotlib axes: fast to draw."""
    n_rows, n_cols = len(rows), rows[0].shape[0]
    h, w = rows[0].shape[1:3]
    gap = 2
    canvas = np.full((n_rows * (h + gap) - gap, n_cols * (w + gap) - gap, 3), 255, np.uint8)
    for r, row in enumerate(rows):
        for c in range(n_cols):
            canvas[r * (h + gap):r * (h + gap) + h, c * (w + gap):c * (w + gap) + w] = np.asarray(
                row[c].cpu())
    scale = max(1.0, 48 / h)
    fig = plt.figure(figsize=(1.2 + canvas.shape[1] * scale / 80,
                              0.5 + canvas.shape[0] * scale / 80))
    ax = fig.add_axes((0.9 / fig.get_figwidth(), 0.05, 1 - 1.0 / fig.get_figwidth(), 0.85))
    ax.imshow(canvas, interpolation="nearest")
    ax.set_xticks([(w + gap) * c + w / 2 for c in range(n_cols)], [f"t+{c}" for c in range(n_cols)],
                  fontsize=6)
    ax.set_yticks([(h + gap) * r + h / 2 for r in range(n_rows)], labels, fontsize=6)
    ax.tick_params(length=0)
    for side in ax.spines.values():
        side.set_visible(False)
    fig.suptitle(title, fontsize=8)
    path = Path(path)
    save_figure(fig, path, dpi=80)
    plt.close(fig)
    return path


def train_world_model(model: WorldModel, dataset: FrameDataset, cfg: Mapping[str, Any] | None,
                      out_dir: str | os.PathLike, logger: Logger | None = None) -> dict[str, Any]:
    """Train ``model`` in place on ``dataset``; returns the last logged scalars and ``step``.

    ``cfg`` keys are those of ``conf/world_model/default.yaml: train`` (see
    ``DEFAULT_TRAIN``). With ``resume`` and an existing ``out_dir/checkpoint.pt``, training
    continues from its step with its optimizer and RNG state up to ``steps`` in total.
    """
    c = check_train_config(cfg)
    out = check_writable(out_dir)
    B, T = int(c["batch_size"]), int(c["seq_len"])
    # the prediction strips need episodes of prediction_k + 1 frames; plain training does not
    need = max(T, int(c["prediction_k"]) + 1) if c["pictures"] else T
    if int(c["refit_steps"]) > 0:
        _open_loop_windows(dataset, int(c["refit_horizon"]))  # refused before any ELBO step
    _check_dataset(dataset, need, model)
    device = torch.device(c["device"])
    model.to(device)
    loss_fn = WorldModelLoss(model, obs_std=c["obs_std"], free_nats=c["free_nats"],
                             overshoot=c["overshoot"], inverse_dynamics=c["inverse_dynamics"],
                             kl_balance=c["kl_balance"], kl_scale=c["kl_scale"],
                             foreground_weight=c["foreground_weight"],
                             background=(median_frame(dataset.frames.get(keys.PIXELS))
                                         if c["foreground_weight"] > 0 else None),
                             proprio=c["proprio"], proprio_keys=tuple(c["proprio_keys"]),
                             **_proprio_stats(dataset, c)).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=c["lr"], weight_decay=c["weight_decay"])
    gen = torch.Generator().manual_seed(int(c["seed"]))
    torch.manual_seed(int(c["seed"]))
    step = 0
    ckpt_path = out / CHECKPOINT
    if c["resume"] and ckpt_path.is_file():
        state = torch.load(ckpt_path, map_location=device, weights_only=True)
        if state["model_config"] != model.config:
            raise ValueError(f"checkpoint {str(ckpt_path)!r} was written for model config "
                             f"{state['model_config']}, not {model.config}")
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        step = int(state["step"])
        torch.set_rng_state(state["torch_rng"])
        gen.set_state(state["sampler_rng"])
    if logger is None:
        logger = CSVLogger(exp_name="world_model", log_dir=str(out))
    buffer = dataset.sequence_buffer(T, B * T, generator=gen)
    pics = (_picture_batch(dataset, int(c["num_pictures"]), int(c["prediction_k"]) + 1,
                           int(c["seed"]) + 1) if c["pictures"] else None)

    def checkpoint() -> None:
        save_world_model(model, ckpt_path, optimizer=opt.state_dict(), step=step,
                         torch_rng=torch.get_rng_state(), sampler_rng=gen.get_state(),
                         train_config={k: v for k, v in c.items() if k != "device"})

    def pictures() -> None:
        if not c["pictures"]:
            return
        model.eval()
        save_reconstructions(model, pics, out / f"reconstructions_{step:06d}.png")
        save_prediction_strips(model, pics, out / f"predictions_{step:06d}.png")
        model.train()

    last: dict[str, Any] = {}
    total = int(c["steps"])
    bar = tqdm(total=total, initial=step, desc="world model", leave=False)
    model.train()
    while step < total:
        seqs = sample_sequences(buffer, B, T).to(device)
        losses = loss_fn(seqs)
        loss = sum(v for k, v in losses.items() if k.startswith("loss_"))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        gnorm = torch.nn.utils.clip_grad_norm_(model.parameters(), c["grad_clip"])
        opt.step()
        step += 1
        bar.update(1)
        if step % int(c["log_every"]) == 0 or step == total:
            last = {k: float(v.detach()) for k, v in losses.items()}
            last.update(loss=float(loss.detach()), grad_norm=float(gnorm))
            for k, v in last.items():
                logger.log_scalar(f"world_model/{k}", v, step=step)
            bar.set_postfix(elbo=f"{last['elbo']:.1f}", mse=f"{last['recon_mse']:.4f}")
        if step % int(c["checkpoint_every"]) == 0:
            checkpoint()
        if step % int(c["image_every"]) == 0:
            pictures()
    bar.close()
    checkpoint()  # the ELBO's state: a resumed run refits again from here, seeded the same
    if int(c["refit_steps"]) > 0:
        refit: dict[str, float] = {}
        for member in range(model.num_members):  # the model's own head, then the ensemble's
            fit = refit_mean_dynamics(model, dataset, steps=int(c["refit_steps"]),
                                      horizon=int(c["refit_horizon"]),
                                      batch_size=int(c["refit_batch_size"]),
                                      lr=float(c["refit_lr"]), seed=int(c["seed"]),
                                      member=member)
            refit.update(fit if member == 0
                         else {f"member_{member}_refit_rel_error": fit["refit_rel_error"]})
        for k, v in refit.items():
            logger.log_scalar(f"world_model/{k}", v, step=step)
        last.update(refit)
    pictures()
    save_world_model(model, out / "world_model.pt", step=step)
    model.eval()
    return {**last, "step": step}


def _open_loop_windows(dataset: FrameDataset, horizon: int) -> torch.Tensor:
    """Indices ``[W, horizon + 1]`` of every window of consecutive frames in one episode."""
    from avid_rl.data.storage import episode_bounds

    starts = [s for lo, hi in episode_bounds(dataset.frames.get(keys.EPISODE))
              for s in range(lo, hi - horizon)]
    if not starts:
        raise ValueError(f"refit_horizon={horizon}: no episode has {horizon + 1} frames")
    return torch.tensor(starts)[:, None] + torch.arange(horizon + 1)[None]


def refit_mean_dynamics(model: WorldModel, dataset: FrameDataset, *, steps: int,
                        horizon: int = 8, batch_size: int = 128, lr: float = 6e-4,
                        seed: int = 0, member: int = 0) -> dict[str, float]:
    """Fit the mean head of the dynamics to roll the frozen encoder's means open loop.

    The ELBO trains ``mu(s, a)`` one step at a time from sampled latents; the planner rolls
    it ``horizon`` steps from an encoder mean. This fits it that way: windows of
    ``horizon + 1`` frames, encoded once (no gradient reaches the encoder, decoder or std
    head), the mean squared open-loop error summed over the window. Returns the last
    batch's error divided by the latents' variance (``refit_rel_error``, the k-step figure
    of :func:`~avid_rl.world_model.evaluate.evaluate_world_model` on training windows).

    ``member`` k > 0 fits ensemble member k instead (``WorldModel(ensemble=K)``), from its
    own initialisation, on a bootstrap resample of the windows drawn with ``seed + k``:
    the members differ where the data leaves the dynamics open.
    """
    idx = _open_loop_windows(dataset, horizon)
    gen = torch.Generator().manual_seed(seed + member)
    if member:
        idx = idx[torch.randint(0, len(idx), (len(idx),), generator=gen)]
    device = next(model.parameters()).device
    model.eval()
    with torch.no_grad():
        pixels = dataset.frames.get(keys.PIXELS)
        means = torch.cat([model.encode(p.to(device))[0] for p in pixels.split(256)])
    actions = dataset.frames.get(keys.ACTION).float().to(device)
    variance = means.var(0).mean().clamp_min(1e-8)
    opt = torch.optim.Adam(model.mean_net(member).parameters(), lr=lr)
    err = torch.zeros(horizon)
    desc = "world model: refit dynamics" + (f", member {member}" if member else "")
    for _ in tqdm(range(steps), desc=desc, leave=False):
        window = idx[torch.randint(0, len(idx), (batch_size,), generator=gen)]
        z, target, act = means[window[:, 0]], means[window[:, 1:]], actions[window[:, :-1]]
        preds = []
        for t in range(horizon):
            z = model.transition(z, act[:, t], member)
            preds.append(z)
        sq = (torch.stack(preds, 1) - target).pow(2).mean((0, 2))  # [horizon]
        opt.zero_grad(set_to_none=True)
        sq.mean().backward()
        opt.step()
        err = sq.detach()
    return {"refit_rel_error": float(err[-1] / variance),
            "refit_rel_error_1": float(err[0] / variance)}

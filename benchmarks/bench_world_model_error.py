"""How far the world model predicts: open-loop latent error relative to the latent variance.

The issue's planning target is an H-step open-loop latent error of at most 0.3 of the
latent variance (1.0 = no better than guessing the mean latent). This trains (or reuses,
from the main job's cache) the world model of each ``--variant`` on the same collected
data and scores it on the episodes it never trained on
(:func:`avid_rl.runs.phases.world_model_split`):

- ``rel_k``: open-loop latent error / latent variance after k predicted steps, k = 1..K;
- ``recon_mse``: pixel error of decode(encode(frame));
- ``probe R^2``: an MLP from the latent to the tcp position, the cup's xy and the finger
  closure (privileged quantities, a diagnostic): a variant that lowers ``rel_k`` by
  forgetting what the planner needs shows here;
- ``tcp_drift_cm``: the tcp probe read from the open-loop prediction against the true tcp,
  median distance per step, beside the same probe read from the frame's own encoding: the
  error in centimetres a plan k steps ahead carries, and beside a linear map from the
  actions alone (with the true start tcp; ``actions_linear``): what the actions say;
- the training wall time, and where its prediction strips are;
- ``world_model_error_strips.png``: for two held-out episodes, the true frames and below
  them each variant's open-loop prediction from the first frame, k steps.

A variant is ``NAME=OVERRIDES`` (space-separated Hydra overrides, empty for the defaults);
overrides after ``--`` apply to all. Writes ``outputs/bench/world_model_error.{json,png}``.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_world_model_error.py \\
        --variant elbo= --variant overshoot=world_model.train.overshoot=1 -- task=coffee

(about 8 min per new `quick` world model on 2 cores, seconds for a cached one; figures in
docs/diagnose.md, "The world model's reach".)
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

import avid_rl  # noqa: F401  (torch before dm_control)
from avid_rl import keys
from avid_rl.data.storage import episode_bounds

OUT = Path("outputs/bench")
STRIP_EPISODES = 2  # held-out episodes in the side-by-side picture


def parse_variant(text: str) -> tuple[str, list[str]]:
    """``NAME=a=1 b=2`` -> ("NAME", ["a=1", "b=2"])."""
    name, sep, rest = text.partition("=")
    if not sep or not name:
        raise SystemExit(f"--variant must be NAME=OVERRIDES (may be empty), got {text!r}")
    return name, rest.split()


def windows(held, starts: list[int], k: int):
    """Frame indices ``[W, k+1]``, pixels and actions of the windows starting at ``starts``."""
    idx = torch.tensor(starts)[:, None] + torch.arange(k + 1)[None]
    pixels = held.frames.get(keys.PIXELS)
    px = pixels[idx.flatten()].reshape(*idx.shape, *pixels.shape[1:])
    act = held.frames.get(keys.ACTION)[idx.flatten()].reshape(*idx.shape, -1).float()
    return idx, px, act


def score(cfg, k: int) -> tuple[dict, tuple[torch.Tensor, torch.Tensor]]:
    """Train-or-reuse the world model of ``cfg`` and score it on its held-out episodes.

    Returns the figures and (true frames, decoded open-loop prediction) of the first
    STRIP_EPISODES held-out episodes, from their first frame, for the picture.
    """
    from bench_latent_probe import fit_probe, probe_r2, r2_score

    from avid_rl.runs.phases import (
        collect_phase,
        load_dataset,
        world_model_phase,
        world_model_split,
    )
    from avid_rl.runs.phases import encode as encode_means
    from avid_rl.world_model.evaluate import evaluate_world_model
    from avid_rl.world_model.train import load_world_model

    _, data = collect_phase(cfg)
    summary = world_model_phase(cfg, data)
    model = load_world_model(summary["model"])
    train, held = world_model_split(load_dataset(data, "robot_random"))
    ev = evaluate_world_model(model, held, k=k)
    z_tr = encode_means(model, train.frames.get(keys.PIXELS))
    z_he = encode_means(model, held.frames.get(keys.PIXELS))

    def readings(ds, key: str, width: int | None = None) -> torch.Tensor:
        y = ds.frames.get((keys.STATE, key)).float().reshape(len(ds), -1)
        return y[:, :width] if width else y

    tcp_probe = fit_probe(z_tr, readings(train, "ee_pos"))  # used twice: R^2 and drift
    with torch.no_grad():
        probe = {"tcp": r2_score(tcp_probe(z_he), readings(held, "ee_pos"))}
    probe["cup_xy"] = probe_r2(z_tr, readings(train, "cup_pos", 2), z_he,
                               readings(held, "cup_pos", 2))
    probe["closure"] = probe_r2(z_tr, readings(train, "grip"), z_he, readings(held, "grip"))
    tcp_drift = predicted_tcp_error(model, held, tcp_probe, k)
    tcp_drift["actions_linear"] = action_linear_tcp_error(train, held, k)
    tcp_drift["actions_linear_without_before"] = action_linear_tcp_error(train, held, k,
                                                                         before=False)
    firsts = [lo for lo, _ in episode_bounds(held.frames.get(keys.EPISODE))][:STRIP_EPISODES]
    _, px, act = windows(held, firsts, k)
    with torch.no_grad():
        predicted = model.decode_pixels(model.open_loop(px[:, 0], act[:, :-1]))
    strips = sorted(Path(summary["model"]).parent.glob("predictions_*.png"),
                    key=lambda p: int(p.stem.split("_")[-1]))
    return ({"rel": [ev[f"pred_latent_rel_{j}"] for j in range(1, k + 1)],
             "latent_variance": ev["latent_variance"], "recon_mse": ev["recon_mse"],
             "windows": ev["windows"], "probe_r2": probe, "tcp_drift_cm": tcp_drift,
             "train_wall_s": summary.get("wall_time_s"),
             "prediction_strip": str(strips[-1]) if strips else None},
            (px, predicted))


@torch.no_grad()
def predicted_tcp_error(model, held, tcp_probe, k: int) -> dict[str, list[float]]:
    """Median distance (cm) between the true tcp at step j and the tcp probe read from the
    open-loop prediction (``predicted``) or from the frame's own encoding (``encoded``, the
    probe's floor), over held-out windows of k + 1 frames, j = 1..k, beside how far the tcp
    really moved (``no_motion``: the error of guessing it stayed): the figure a grasp
    planned k steps ahead has to beat (a few cm)."""
    starts = [s for lo, hi in episode_bounds(held.frames.get(keys.EPISODE))
              for s in range(lo, hi - k, k)]
    idx, px, act = windows(held, starts, k)
    tcp = held.frames.get((keys.STATE, "ee_pos")).float()[idx]  # [W, k+1, 3]
    model.eval()
    pred = model.open_loop(px[:, 0], act[:, :-1])[:, 1:]
    enc = torch.cat([model.encode(p)[0] for p in px[:, 1:].split(64)])
    out = {}
    for name, z in (("predicted", pred), ("encoded", enc)):
        err = (tcp_probe(z) - tcp[:, 1:]).norm(dim=-1)  # [W, k]
        out[name] = [round(100 * float(e), 1) for e in err.median(0).values]
    still = (tcp[:, :1] - tcp[:, 1:]).norm(dim=-1)  # guessing the tcp never moved
    out["no_motion"] = [round(100 * float(e), 1) for e in still.median(0).values]
    return out


def action_linear_tcp_error(train, held, k: int, before: bool = True) -> list[float]:
    """Median distance (cm) at j = 1..k of a linear map from the window's summed actions and
    the action before it (the arm trails its mocap target) to the tcp's displacement, fit
    on the training episodes, from the true start tcp: what the actions alone say about
    where the gripper goes, a reference for ``predicted`` (privileged, a diagnostic).
    ``before=False`` leaves the action before out: the share of the arm's lag."""
    def design(ds):
        starts = [s for lo, hi in episode_bounds(ds.frames.get(keys.EPISODE))
                  for s in range(lo + 1, hi - k, k)]
        idx, _, act = windows(ds, starts, k)
        previous = ds.frames.get(keys.ACTION).float()[idx[:, 0] - 1, :3]
        return act[..., :3], previous, ds.frames.get((keys.STATE, "ee_pos")).float()[idx]

    (a_tr, b_tr, t_tr), (a_he, b_he, t_he) = design(train), design(held)
    out = []
    for j in range(1, k + 1):
        x_tr = torch.cat([a_tr[:, :j].sum(1), *[b_tr] * before, torch.ones(len(a_tr), 1)], 1)
        x_he = torch.cat([a_he[:, :j].sum(1), *[b_he] * before, torch.ones(len(a_he), 1)], 1)
        w = torch.linalg.lstsq(x_tr, t_tr[:, j] - t_tr[:, 0]).solution
        err = (x_he @ w - (t_he[:, j] - t_he[:, 0])).norm(dim=-1)
        out.append(round(100 * float(err.median()), 1))
    return out


def plot(results: dict, k: int, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    steps = list(range(1, k + 1))
    for name, r in results.items():
        ax.plot(steps, r["rel"], marker="o", label=name)
    ax.axhline(0.3, color="grey", ls="--", lw=1, label="target 0.3")
    ax.set_xlabel("open-loop steps k")
    ax.set_ylabel("latent error / latent variance")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    ax.set_title("world model, held-out episodes", fontsize=10)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)


def write_strips(pictures: dict, png: Path, scale: int = 2) -> None:
    """Per held-out episode: the true frames, then each variant's open-loop prediction."""
    import imageio.v3 as iio
    import numpy as np

    true = next(iter(pictures.values()))[0]  # the same frames for every variant
    rows = []
    for e in range(true.shape[0]):
        rows.append(torch.cat(list(true[e]), dim=1))
        rows += [torch.cat(list(pred[e]), dim=1) for _, pred in pictures.values()]
    grid = torch.cat(rows, dim=0).numpy()
    iio.imwrite(png, np.kron(grid, np.ones((scale, scale, 1), dtype=np.uint8)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--variant", action="append", default=None,
                   help="NAME=OVERRIDES (repeatable; default: the configured world model)")
    p.add_argument("--k", type=int, default=8, help="open-loop steps (the planning horizon)")
    p.add_argument("--preset", default="quick")
    p.add_argument("overrides", nargs="*", help="Hydra overrides for every variant (after --)")
    args = p.parse_args()

    from hydra import compose, initialize_config_dir

    from avid_rl import config_dir
    from avid_rl.threads import configure_threads

    variants = [parse_variant(v) for v in (args.variant or ["default="])]
    results: dict = {}
    pictures: dict = {}
    for name, extra in variants:
        with initialize_config_dir(config_dir(), version_base="1.3"):
            cfg = compose("config", overrides=[f"preset={args.preset}", *args.overrides, *extra])
        configure_threads(cfg.get("threads"))
        t0 = time.monotonic()
        r, pictures[name] = score(cfg, args.k)
        r.update(overrides=extra, bench_s=round(time.monotonic() - t0, 1))
        results[name] = r
        rel = r["rel"]
        print(f"{name}: rel k=1 {rel[0]:.2f}, k=3 {rel[min(2, args.k - 1)]:.2f}, "
              f"k={args.k} {rel[-1]:.2f}; recon {r['recon_mse']:.4f}; probe R^2 "
              f"{ {n: v for n, v in r['probe_r2'].items()} }; tcp read from the prediction "
              f"{r['tcp_drift_cm']['predicted'][-1]} cm off at k={args.k} (from the frame "
              f"{r['tcp_drift_cm']['encoded'][-1]}, guessing no motion "
              f"{r['tcp_drift_cm']['no_motion'][-1]}, linear in the actions "
              f"{r['tcp_drift_cm']['actions_linear'][-1]}, without the one before "
              f"{r['tcp_drift_cm']['actions_linear_without_before'][-1]}); trained in "
              f"{(r['train_wall_s'] or 0) / 60:.1f} min; strips {r['prediction_strip']}",
              flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    write_strips(pictures, OUT / "world_model_error_strips.png")
    (OUT / "world_model_error.json").write_text(json.dumps(
        {"preset": args.preset, "overrides": args.overrides, "k": args.k,
         "results": results}, indent=2))
    plot(results, args.k, OUT / "world_model_error.png")
    print(f"wrote {OUT / 'world_model_error.json'}, {OUT / 'world_model_error.png'} and "
          f"{OUT / 'world_model_error_strips.png'} (per held-out episode: the true frames, then "
          f"each variant's open-loop prediction, in the order {list(results)})")
    print("rerun: PYTHONPATH=. .venv/bin/python benchmarks/bench_world_model_error.py "
          + " ".join(f"--variant '{n}={' '.join(o)}'" for n, o in variants)
          + (" -- " + " ".join(args.overrides) if args.overrides else ""))


if __name__ == "__main__":
    main()

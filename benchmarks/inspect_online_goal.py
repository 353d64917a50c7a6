"""Does a finished run's C_goal fire on the goal frames it reached in its own online loop?

Loads the checkpoint of a main-job run (the world model and classifiers after Algorithm 1),
encodes every online frame the loop recorded, and splits them by whether the stage's
predicate held (the recorded state only sorts the frames: a diagnostic, never AVID's
reward). Reports C_goal (the head alpha is tested against) and the reward's head on both
groups, how many of the loop's forward attempts at the stage held its predicate on any
frame, and where the goal frames rank against the classifiers' last negatives pool. With
``--plot`` it also draws, per run, the highest C_goal of every forward attempt at that
stage with the oracle's answers marked (what each "yes" / "no" did to the classifier).
Encoding takes about 20 s per run on the cached phases. It needs finished runs, so it is
an inspection tool, not one of ``make bench``'s ``bench_*.py``. Run (the overrides are the
run's own, they rebuild its components):

    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/inspect_online_goal.py \\
        outputs/<run> [more runs] [--stage 1] [--plot out.png] -- preset=long \\
        task=cup_retrieval translator=oracle <the run's overrides>
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

import avid_rl  # noqa: F401  (torch before dm_control)


def quantiles(x: torch.Tensor) -> str:
    if not len(x):
        return "-"
    q = torch.quantile(x.float(), torch.tensor([0.1, 0.5, 0.9]))
    return f"median {q[1]:.2f} [{q[0]:.2f}, {q[2]:.2f}]"


def online_frames(run: Path, stage: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(pixels uint8 [N, H, W, 3], bool [N]: the stage's predicate held, int [N]: the goal
    each frame's action was planned towards) of the loop."""
    from avid_rl.data.storage import load_frames
    from avid_rl.learning.stagewise import DATA_DIR

    chunks = sorted((run / "train" / DATA_DIR).glob("chunk_*"))
    if not chunks:
        raise FileNotFoundError(f"no online frames under {str(run / 'train' / DATA_DIR)!r}")
    pixels, held, goal = [], [], []
    for chunk in chunks:
        frames, _ = load_frames(chunk)
        pixels.append(frames["pixels"].clone())
        held.append(frames["state", "predicates"][:, stage - 1].clone().bool())
        goal.append(frames["stage"].reshape(-1).clone())
    return torch.cat(pixels), torch.cat(held), torch.cat(goal)


def attempts_reaching(run: Path, stage: int, held: torch.Tensor, goal: torch.Tensor
                      ) -> tuple[int, int]:
    """(forward attempts at ``stage`` on whose frames its predicate held, all of them).

    An attempt's frames run from the attempt log's image count before it to its own (its
    reset included); of those, the frames planned towards ``stage`` and the one they led to.
    """
    from avid_rl.learning.evaluate import read_attempt_log
    from avid_rl.learning.stagewise import ATTEMPT_LOG

    start, reached, total = 0, 0, 0
    for r in read_attempt_log(run / "train" / ATTEMPT_LOG):
        stop = min(int(r["images"]), len(held))
        if r["stage"] == stage and not r["reverse"]:
            total += 1
            mine = torch.nonzero(goal[start:stop] == stage).flatten()
            if len(mine):
                last = min(start + int(mine[-1]) + 2, stop)
                reached += bool(held[start + int(mine[0]):last].any())
        start = stop
    return reached, total


def plot_attempt_peaks(runs: list[Path], stage: int, alpha: float, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(runs), figsize=(4.5 * len(runs), 2.6), sharey=True,
                             squeeze=False)
    for ax, run in zip(axes[0], runs, strict=True):
        rows = [json.loads(x) for x in (run / "train" / "attempts.jsonl").read_text().splitlines()
                if x.strip()]
        at = [r for r in rows if r["stage"] == stage and not r["reverse"]]
        ax.plot([r["attempt"] for r in at], [r["max_prob"] for r in at], "o-", ms=3,
                label=f"highest C_{stage} in the attempt")
        for r in at:
            if r["outcome"] in ("success", "failure"):
                ax.axvline(r["attempt"], lw=0.8, alpha=0.7,
                           color="C2" if r["outcome"] == "success" else "C3")
        ax.axhline(alpha, color="k", ls=":", lw=0.8)
        ax.set_title(run.name, fontsize=8)
        ax.set_xlabel("attempt (all stages)", fontsize=8)
    axes[0][0].set_ylabel(f"C_{stage}", fontsize=8)
    axes[0][0].legend(fontsize=7, loc="center right")
    fig.suptitle(f"green: 'yes' at stage {stage}, red: 'no' at stage {stage}, dotted: alpha",
                 fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="main-job run folders")
    parser.add_argument("--stage", type=int, default=1)
    parser.add_argument("--plot", type=Path, default=None, help="attempt-peaks PNG")
    argv = sys.argv[1:]
    cut = argv.index("--") if "--" in argv else len(argv)
    args, overrides = parser.parse_args(argv[:cut]), argv[cut + 1:]
    print("command:", " ".join([".venv/bin/python", *sys.argv]), flush=True)

    from hydra import compose, initialize_config_dir

    from avid_rl import config_dir
    from avid_rl.learning.stagewise import load_trained
    from avid_rl.runs.components import LatentModel, to_plain
    from avid_rl.runs.phases import trained_components
    from avid_rl.threads import configure_threads

    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=overrides)
    configure_threads(cfg.get("threads"))
    _, _, world_model, classifiers = trained_components(cfg)
    alpha = float(cfg.algorithm.alpha)
    for run in args.runs:
        model = LatentModel(world_model, to_plain(cfg.world_model.train), run / "train")
        load_trained(run / "train", model, classifiers)
        pixels, held, goal = online_frames(run, args.stage)
        with torch.no_grad():
            z = torch.cat([model.encode(p) for p in pixels.split(256)])
            c = classifiers.prob(z, args.stage)
            reward = classifiers.log_prob(z, args.stage).exp()
            pool = torch.cat([model.encode(p) for p in classifiers.background.split(256)])
            top = torch.quantile(classifiers.prob(pool, args.stage), 0.75)
        print(f"{run}: {len(held)} online frames, stage {args.stage} held in {int(held.sum())}")
        reached, total = attempts_reaching(run, args.stage, held, goal)
        print(f"  forward attempts at stage {args.stage}: {total}, its predicate held on the "
              f"frames of {reached}")
        for name, mask in (("held", held), ("not held", ~held)):
            print(f"  {name:>8}: C_{args.stage} {quantiles(c[mask])}, above alpha "
                  f"{(c[mask] > alpha).float().mean():.1%}; reward's C {quantiles(reward[mask])}")
        print(f"  negatives pool ({len(pool)} frames): its top quarter by C starts at "
              f"{float(top):.3f}; held frames above that: {(c[held] > top).float().mean():.0%}")
    if args.plot is not None:
        plot_attempt_peaks(args.runs, args.stage, alpha, args.plot)


if __name__ == "__main__":
    main()

"""Can AVID's world model plan in the smallest pixel lab? (a measured negative result)

The lab: a 5-px square on a 32x32 image moved by ``action[:2]`` (4 px per unit), the
world model of ``conf/world_model`` trained on random episodes, stage classifiers on renders
of the goal region (right third). It prints, for the trained model:

- ``latent_var``: variance of the encoder means (near 0: the posterior collapsed);
- ``err1 / identity``: one-step error of the mean dynamics against the error of predicting
  "no change" (> 1: the learned dynamics are worse than standing still);
- ``direction``: from 4 start positions, does the model pick the same best constant action
  (of +x, -x, +y, -y over ``--horizon`` steps, scored by sum log C_1) as the true renders?

Run: ``PYTHONPATH=. .venv/bin/python benchmarks/bench_square_lab.py [--steps 1500]
[--overshoot 0] [--hidden 32] [--seed 0]`` (about 30 s per model on one core).
"""

from __future__ import annotations

import argparse
import json
import tempfile

import torch

from avid_rl.testing import moving_square_dataset
from avid_rl.testing.moving_square import render_squares
from avid_rl.world_model import StageClassifiers, WorldModel
from avid_rl.world_model.train import train_world_model

SIZE, SIDE, STEP_PX = 32, 5, 4.0
HI = SIZE - SIDE
DIRS = {"+x": (1.0, 0.0), "-x": (-1.0, 0.0), "+y": (0.0, 1.0), "-y": (0.0, -1.0)}


def render(xy: torch.Tensor, red: torch.Tensor | None = None) -> torch.Tensor:
    red = torch.zeros(len(xy), dtype=torch.bool) if red is None else red
    return render_squares(xy, red, SIZE, SIDE)


def goal_images(g: torch.Generator, n: int = 8) -> dict[int, torch.Tensor]:
    """Stage 0: the start corner; stage 1: the right third (the instruction images)."""
    lo = {0: (0.0, 0.0), 1: (2 * SIZE / 3 - SIDE / 2 + 1, SIZE / 3)}
    span = torch.tensor([SIZE / 3 - 2.0, SIZE / 3 - 2.0])
    return {s: render((torch.tensor(xy) + torch.rand(n, 2, generator=g) * span).clamp(0, HI))
            for s, xy in lo.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--overshoot", type=float, default=0.0)
    ap.add_argument("--hidden", type=int, nargs="*", default=[32])
    ap.add_argument("--horizon", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(a.seed)
    data = moving_square_dataset(num_episodes=40, length=16, image_size=SIZE, side=SIDE,
                                 step_px=STEP_PX, seed=0)
    wm = WorldModel(latent_dim=8, image_size=SIZE, channels=8, dynamics_hidden=[64, 64])
    cfg = dict(steps=a.steps, batch_size=16, seq_len=6, log_every=50, checkpoint_every=10**6,
               image_every=10**6, prediction_k=4, pictures=False, resume=False, seed=a.seed,
               overshoot=a.overshoot)
    with tempfile.TemporaryDirectory() as tmp:
        train_world_model(wm, data, cfg, tmp)
    wm.eval()

    def enc(px: torch.Tensor) -> torch.Tensor:
        return wm.encode(px)[0]

    clf = StageClassifiers(num_stages=1, latent_dim=8, hidden=a.hidden, steps=300, seed=0)
    for s, im in goal_images(torch.Generator().manual_seed(1)).items():
        clf.add_positives(s, im)
    clf.fit(encode=enc, negatives_pool=data.frames["pixels"])
    g = torch.Generator().manual_seed(3)
    xy0 = torch.rand(200, 2, generator=g) * 20
    act = torch.rand(200, 4, generator=g) * 2 - 1
    xy1 = (xy0 + STEP_PX * act[:, :2]).clamp(0, HI)
    agree, rows = 0, []
    with torch.no_grad():
        z0, z1 = enc(render(xy0)), enc(render(xy1, act[:, 3] > 0))  # grip paints it red
        err1 = float((wm.transition(z0, act) - z1).pow(2).mean())
        identity = float((z1 - z0).pow(2).mean())
        for start in torch.tensor([[3.0, 3.0], [8.0, 5.0], [5.0, 10.0], [12.0, 12.0]]):
            score = {"model": {}, "true": {}}
            for name, (dx, dy) in DIRS.items():
                step = torch.tensor([[dx, dy, 0.0, -1.0]])
                z, xy = enc(render(start[None])), start[None].clone()
                score["model"][name] = score["true"][name] = 0.0
                for _ in range(a.horizon):
                    z = wm.transition(z, step)
                    xy = (xy + STEP_PX * step[:, :2]).clamp(0, HI)
                    score["model"][name] += float(clf.log_prob(z, 1))
                    score["true"][name] += float(clf.log_prob(enc(render(xy)), 1))
            best = {k: max(v, key=v.get) for k, v in score.items()}
            agree += best["model"] == best["true"]
            rows.append({"start": start.tolist(), **best})
    print(json.dumps({"args": vars(a), "latent_var": float(z0.var(0).mean()),
                      "err1_over_identity": err1 / max(identity, 1e-12),
                      "direction_agreement": f"{agree}/4", "starts": rows}, indent=1))
    print("rerun: PYTHONPATH=. .venv/bin/python benchmarks/bench_square_lab.py --steps 1500")


if __name__ == "__main__":
    main()

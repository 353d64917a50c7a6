"""Per-step costs of the comparison methods at the quick preset's sizes (64×64, CPU).

    .venv/bin/python benchmarks/bench_methods.py [--threads 1]

Prints the time of one training step of each network and of one planning call (what
an evaluation step costs) for pixel-space CEM and TCN's latent CEM with decoded-frame
rewards, so a preset's wall time can be estimated before a sweep:
train steps × step time + trials × steps × plan time.
"""

from __future__ import annotations

import argparse
import time

import torch

import avid_rl  # noqa: F401
from avid_rl.methods.bco import InverseModel, fit_inverse
from avid_rl.methods.common import ConvPolicyNet, fit_policy
from avid_rl.methods.pixel_space import (
    PixelCEM,
    PixelDynamics,
    PixelStageClassifiers,
    fit_classifiers,
    fit_dynamics,
)
from avid_rl.methods.tcn import TCNEmbedding, TCNReward, fit_tcn


def timed(fn, repeats: int) -> float:
    fn()  # warm-up
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - start) / repeats


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=20, help="training steps per measurement")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    g = torch.Generator().manual_seed(0)
    px = torch.randint(0, 256, (400, 64, 64, 3), dtype=torch.uint8, generator=g)
    act = torch.rand(400, 4, generator=g) * 2 - 1
    n = args.steps
    rows = []
    net = ConvPolicyNet(4, 16, 64, 64)
    rows.append(("bc/bco policy step (batch 64)", timed(lambda: fit_policy(
        net, px, act, steps=n, batch_size=64, lr=1e-3, loss="mse", seed=0,
        augment_pad=2), 1) / n))
    inv = InverseModel(4, 16, 64, 64)
    rows.append(("bco inverse-model step (batch 64)", timed(lambda: fit_inverse(
        inv, px[:-1], act[:-1], px[1:], steps=n, batch_size=64, lr=1e-3, seed=0), 1) / n))
    dyn = PixelDynamics(4, 16)
    rows.append(("pixel dynamics step (batch 32)", timed(lambda: fit_dynamics(
        dyn, px[:-1], act[:-1], px[1:], steps=n, batch_size=32, lr=1e-3, seed=0), 1) / n))
    clf = PixelStageClassifiers(3, 16, 64, 64)
    pos = {i: px[i * 10:(i + 1) * 10] for i in range(4)}
    rows.append(("pixel classifiers step (4 heads, batch 32)", timed(lambda: fit_classifiers(
        clf, pos, px, steps=n, batch_size=32, lr=1e-3, augment_pad=2, seed=0), 1) / n))
    cem = PixelCEM(dyn, clf, horizon=5, num_candidates=64, num_elites=8, iterations=3)
    rows.append(("pixel CEM plan (64 cand x 5 steps x 3 iters)",
                 timed(lambda: cem.plan(px[0], 1), 3)))
    tcn = TCNEmbedding(32, 16, 64)
    rows.append(("tcn triplet step (batch 32)", timed(lambda: fit_tcn(
        tcn, px, [(0, 200), (200, 400)], steps=n, batch_size=32, lr=3e-4, margin=0.2,
        pos_window=2, neg_gap=8, augment_pad=2, seed=0), 1) / n))
    from avid_rl.planners.cem import LatentCEM
    from avid_rl.world_model.model import WorldModel

    wm = WorldModel(latent_dim=32, channels=32).eval()
    targets = tcn.embed_pixels(px[:60])
    reward = TCNReward(tcn, wm, targets, 8)
    planner = LatentCEM(wm, reward, horizon=8, num_candidates=100, num_elites=10,
                        iterations=3, seed=0)
    z = wm.encode(px[:1])[0].detach()
    rows.append(("tcn latent CEM plan (100 cand x 8 steps x 3 iters, decode+embed)",
                 timed(lambda: planner.plan(z), 2)))
    from avid_rl.methods.tcn import AmortizedEmbedding

    fast = TCNReward(tcn, wm, targets, 8, amortized=AmortizedEmbedding(32, 32).eval())
    quick_cem = LatentCEM(wm, fast, horizon=8, num_candidates=300, num_elites=30,
                          iterations=3, seed=0)
    rows.append(("tcn latent CEM plan (300 cand x 8 steps x 3 iters, amortized psi(z))",
                 timed(lambda: quick_cem.plan(z), 5)))
    from avid_rl.learning.stagewise import log_prob_reward
    from avid_rl.world_model import StageClassifiers

    avid_cem = LatentCEM(wm, log_prob_reward(StageClassifiers(1, 32), 1), horizon=8,
                         num_candidates=300, num_elites=30, iterations=3, seed=0)
    rows.append(("avid latent CEM plan (300 cand x 8 steps x 3 iters, log C reward)",
                 timed(lambda: avid_cem.plan(z), 5)))
    print(f"threads={args.threads}")
    for name, t in rows:
        print(f"{name:70s} {1000 * t:9.1f} ms")
    print("rerun: .venv/bin/python benchmarks/bench_methods.py --threads", args.threads)


if __name__ == "__main__":
    main()

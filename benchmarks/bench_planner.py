"""Plan latency: our LatentCEM vs TorchRL's CEMPlanner, same model and settings, one run.

Setting (the issue's): N=1000 candidates, 100 elites, 5 iterations, horizon 10, latent 32,
action 4, dynamics 2x256 MLP, reward = a StageClassifiers head (log C(latent)). Prints the
median plan latency of each planner, the matmul FLOPs of one plan, the achieved GFLOP/s,
the float32 FLOP bound measured on this machine (a bare addmm chain of the same shapes),
peak resident memory, the cost of iCEM's colored noise (``planner.noise_beta``), and the
latency at conf/planner/cem.yaml's defaults.

    .venv/bin/python benchmarks/bench_planner.py [--repeats 15] [--threads 1]

The machine may be shared: compare numbers from the same run only.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf

import avid_rl  # noqa: F401  (import order)
from avid_rl.planners import LatentCEM, TorchRLCEM
from avid_rl.world_model import StageClassifiers, WorldModel

ROOT = Path(__file__).resolve().parent.parent
SETTING = dict(horizon=10, num_candidates=1000, num_elites=100, iterations=5)


def median_ms(fn, repeats: int) -> float:
    fn()
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def flop_bound_chain(model: WorldModel, rows: int, steps: int):
    """The bare float32 matmul chain of one plan (addmm per layer, nothing else): the bound."""
    lins = [m for m in model.dynamics_net.mean_net if isinstance(m, torch.nn.Linear)]
    xs = [torch.randn(rows, lin.in_features) for lin in lins]
    wts = [(lin.weight.detach().t().contiguous(), lin.bias.detach()) for lin in lins]
    outs = [torch.empty(rows, lin.out_features) for lin in lins]

    def chain() -> None:
        for _ in range(steps):
            for x, (w, b), o in zip(xs, wts, outs, strict=True):
                torch.addmm(b, x, w, out=o)

    return chain


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="LatentCEM vs TorchRL CEMPlanner plan latency")
    p.add_argument("--repeats", type=int, default=15)
    p.add_argument("--threads", type=int, default=1,
                   help="torch intra-op threads (0 = torch default; >1 thrashes on a busy machine)")
    a = p.parse_args(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    model = WorldModel(latent_dim=32, action_dim=4, image_size=64, channels=16,
                       dynamics_hidden=[256, 256]).eval()
    for prm in model.parameters():
        prm.requires_grad_(False)
    clf = StageClassifiers(num_stages=3, latent_dim=32, hidden=[64]).eval()
    reward = lambda z: clf.log_prob(z, 1)  # noqa: E731
    z = torch.randn(1, 32)

    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, "
          f"cpu capability {torch.backends.cpu.get_cpu_capability()}")
    print(f"setting: {SETTING}, latent 32, action 4, dynamics 2x256 "
          f"({model.config['dynamics_activation']})")
    planners = {
        "torchrl_cem": TorchRLCEM(model, reward, action_dim=4, **SETTING),
        "cem (fp32)": LatentCEM(model, reward, seed=0, **SETTING),
        "cem (bf16)": LatentCEM(model, reward, seed=0, matmul_dtype="bfloat16", **SETTING),
        "cem (fp32, unfused)": LatentCEM(model, reward, seed=0, fused=False, **SETTING),
        # planner.noise_beta: the colored-noise draw (an FFT per iteration) on top of fp32
        "cem (fp32, noise_beta=3)": LatentCEM(model, reward, seed=0, noise_beta=3.0,
                                              **SETTING),
    }
    flops = planners["cem (fp32)"].flops_per_plan()
    chain = flop_bound_chain(model, 1000, 10 * 5)
    # round robin: every repeat times each planner once, so load from other users of a
    # shared machine hits all of them alike; the medians are compared
    times: dict[str, list[float]] = {name: [] for name in planners}
    times["fp32 matmul bound"] = []
    for planner in planners.values():
        planner.act(z)
    chain()
    for _ in range(a.repeats):
        t = time.perf_counter()
        chain()
        times["fp32 matmul bound"].append(time.perf_counter() - t)
        for name, planner in planners.items():
            planner.reset()
            t = time.perf_counter()
            planner.act(z)
            times[name].append(time.perf_counter() - t)
    results = {name: 1e3 * statistics.median(ts) for name, ts in times.items()}
    bound_ms = results.pop("fp32 matmul bound")
    print(f"dynamics matmul FLOPs per plan: {flops / 1e9:.2f} GFLOP; float32 bound here: "
          f"{bound_ms:.1f} ms ({flops / bound_ms / 1e6:.0f} GFLOP/s, bare addmm chain)")
    ref = results["torchrl_cem"]
    print(f"{'planner':<22}{'ms/plan':>10}{'GFLOP/s':>10}{'vs torchrl':>12}{'vs bound':>10}")
    for name, ms in results.items():
        print(f"{name:<22}{ms:>10.1f}{flops / (ms / 1e3) / 1e9:>10.0f}{ref / ms:>11.2f}x"
              f"{ms / bound_ms:>9.2f}x")

    # batch of envs: 4 envs planned in one call (rows = 4 x 1000)
    cem = planners["cem (fp32)"]
    zb = torch.randn(4, 32)
    ms_b = median_ms(lambda: (cem.reset(), cem.plan(zb)), max(3, a.repeats // 3))
    print(f"cem (fp32), batch of 4 envs in one plan: {ms_b:.1f} ms ({ms_b / 4:.1f} ms per env)")

    # the planner's sizes interpolate the config's `search` group: resolve them against it
    cfg = OmegaConf.create({
        "search": OmegaConf.load(ROOT / "conf" / "config.yaml").search, "seed": 0,
        "planner": OmegaConf.load(ROOT / "conf" / "planner" / "cem.yaml")})
    kw = {k: v for k, v in OmegaConf.to_container(cfg.planner, resolve=True).items()
          if not k.startswith("_") and k != "seed"}
    rl = LatentCEM(model, reward, seed=0, **kw)
    ms_rl = median_ms(lambda: (rl.reset(), rl.act(z)), a.repeats)
    print(f"RL-loop config conf/planner/cem.yaml ({kw['num_candidates']} cand, "
          f"{kw['num_elites']} elites, {kw['iterations']} it, H={kw['horizon']}, "
          f"matmul_dtype={kw['matmul_dtype']} -> {rl._matmul_dtype(z)}): {ms_rl:.1f} ms/plan")
    print(f"peak RSS: {peak_rss_mb():.0f} MB")
    print("rerun: .venv/bin/python benchmarks/bench_planner.py " + " ".join(sys.argv[1:]))


if __name__ == "__main__":
    main()

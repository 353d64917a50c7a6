"""CycleGAN training throughput and fidelity-per-wall-time: default vs reference config.

Both configurations train for the same wall time on the same synthetic *paired* domain
(avid_rl.testing.paired_scenes.paired_scenes: a skin-toned hand vs a grey gripper at the same
place in the same scene; trained unpaired), each in its own subprocess so peak memory is its
own. Reported: image pairs/s, steps, L1 and PSNR of G(human) against the known robot image
on 128 held-out scenes, peak RSS. The reference is the CycleGAN paper's size (ResNet 6 blocks,
ngf=ndf=64, batch 1, fp32); the default is conf/translator/cyclegan.yaml.

Rerun: .venv/bin/python benchmarks/bench_cyclegan.py [--seconds 150] [--threads 2]
(use --threads 1 when other jobs share the CPU: two threads on a loaded 2-core machine
spend most of their time waiting for each other)
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf

import avid_rl  # noqa: F401  (import order)
from avid_rl import config_dir
from avid_rl.testing.paired_scenes import paired_scenes
from avid_rl.translation.fidelity import l1_error, psnr
from avid_rl.translation.train import CycleGANTrainer, build_cyclegan, resolve_config


def configs() -> dict[str, dict]:
    path = Path(config_dir()) / "translator" / "cyclegan.yaml"
    default = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    reference = {"build": dict(default["build"], ngf=64, ndf=64, n_blocks=6),
                 "train": dict(default["train"], batch_size=1, bf16=False, channels_last=False)}
    return {"default": default, "reference": reference}


def run_one(name: str, seconds: float, threads: int, seed: int) -> dict:
    torch.set_num_threads(threads)
    full = resolve_config(configs()[name])
    train = dict(full["train"], seed=seed)
    human, _ = paired_scenes(512, 64, seed=seed)
    _, robot = paired_scenes(512, 64, seed=seed + 1)  # unpaired: other scenes
    test_h, test_r = paired_scenes(128, 64, seed=seed + 2)
    torch.manual_seed(seed)
    model = build_cyclegan(full["build"])
    trainer = CycleGANTrainer(model, train, torch.device("cpu"))
    bs = int(train["batch_size"])
    warmup = 3  # first steps build kernels; timed for fidelity, not for throughput
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        ix = torch.randint(len(human), (bs,), generator=trainer.generator)
        iy = torch.randint(len(robot), (bs,), generator=trainer.generator)
        trainer.step(trainer.batch(human, ix), trainer.batch(robot, iy))
        steps += 1
        if steps == warmup:
            t_warm = time.perf_counter()
    elapsed = time.perf_counter() - t0
    rate = (steps - warmup) * bs / (time.perf_counter() - t_warm) if steps > warmup else 0.0
    model.eval()
    out = model(test_h)
    return {"name": name, "steps": steps, "batch_size": bs, "seconds": elapsed,
            "pairs_per_s": rate, "l1": l1_error(out, test_r),
            "psnr_db": psnr(out, test_r), "identity_l1": l1_error(test_h, test_r),
            "bf16": trainer.bf16, "threads": threads,
            "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "build": {k: v for k, v in full["build"].items() if k != "_target_"}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=150.0, help="training wall time each")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--one", choices=["default", "reference"], help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(run_one(args.one, args.seconds, args.threads, args.seed)))
        return
    results = []
    for name in ("default", "reference"):
        cmd = [sys.executable, __file__, "--one", name, "--seconds", str(args.seconds),
               "--threads", str(args.threads), "--seed", str(args.seed)]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode:
            raise SystemExit(f"{name} run failed:\n{proc.stderr}")
        results.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    print(f"CycleGAN training on this CPU, {args.seconds:.0f} s wall each, "
          f"{args.threads} threads, synthetic paired 64x64 scenes (128 held out); "
          f"load average before: {os.getloadavg()[0]:.2f}")
    print(f"{'config':10s} {'net':24s} {'batch':>5s} {'bf16':>5s} {'pairs/s':>8s} "
          f"{'steps':>6s} {'L1':>7s} {'PSNR dB':>8s} {'peak MiB':>9s}")
    for r in results:
        b = r["build"]
        net = f"ngf{b['ngf']} ndf{b['ndf']} {b['n_blocks']}blk"
        print(f"{r['name']:10s} {net:24s} {r['batch_size']:5d} {str(r['bf16']):>5s} "
              f"{r['pairs_per_s']:8.2f} {r['steps']:6d} {r['l1']:7.4f} {r['psnr_db']:8.2f} "
              f"{r['peak_rss_mib']:9.0f}")
    print(f"identity (no translation) L1 {results[0]['identity_l1']:.4f}")
    d, ref = results
    print(f"speed-up {d['pairs_per_s'] / ref['pairs_per_s']:.1f}x; default L1 "
          f"{'<=' if d['l1'] <= ref['l1'] else '>'} reference L1 at equal wall time")
    print(f"rerun: .venv/bin/python benchmarks/bench_cyclegan.py --seconds {args.seconds:.0f} "
          f"--threads {args.threads}")


if __name__ == "__main__":
    main()

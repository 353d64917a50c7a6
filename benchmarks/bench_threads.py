"""Intra-op threads under a shared CPU: CycleGAN and world-model training steps, alone and
with one competing CPU-bound process, at 1 thread and at the machine's share.

Each (threads, competitor) cell runs in a fresh subprocess: 20 CycleGAN steps and 50
world-model steps at the ``quick`` sizes on random uint8 images, timed after a warm-up.
The competitor is another process doing float32 matmuls on one thread (what a second
job, a test run or a rendering loop does to this machine). Prints seconds per step and the
slow-down each cell suffers from the competitor; ``threads: null`` (the default) picks the
CPUs this process may use (affinity, cgroup quota) divided by the jobs a sweep runs side by
side (``AVID_RL_PARALLEL_JOBS``), see avid_rl/threads.py.

Rerun: PYTHONPATH=. .venv/bin/python benchmarks/bench_threads.py [--cyclegan-steps 20]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

WORKER = textwrap.dedent("""
    import json, sys, time, torch
    import avid_rl  # noqa: F401
    from hydra import compose, initialize_config_dir
    from avid_rl import config_dir
    from avid_rl.translation.train import CycleGANTrainer, build_cyclegan, resolve_config
    from avid_rl.world_model.loss import WorldModelLoss
    from avid_rl.runs.components import build_world_model, to_plain
    threads, cg_steps, wm_steps = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=["preset=quick"])
    full = resolve_config(to_plain(cfg.translator))
    trainer = CycleGANTrainer(build_cyclegan(full["build"]), full["train"], torch.device("cpu"))
    bs = int(full["train"]["batch_size"])
    imgs = torch.randint(0, 256, (64, 64, 64, 3), dtype=torch.uint8)
    def cg_step():
        ix = torch.randint(64, (bs,)); iy = torch.randint(64, (bs,))
        trainer.step(trainer.batch(imgs, ix), trainer.batch(imgs, iy))
    model = build_world_model(cfg)
    loss_fn = WorldModelLoss(model, **{k: v for k, v in to_plain(cfg.world_model.train).items()
                                       if k in ("obs_std", "free_nats", "kl_balance",
                                                "kl_scale", "overshoot")})
    opt = torch.optim.Adam(model.parameters(), 6e-4)
    B, T = int(cfg.world_model.train.batch_size), int(cfg.world_model.train.seq_len)
    seq_px = torch.randint(0, 256, (B, T, 64, 64, 3), dtype=torch.uint8)
    seq_a = torch.rand(B, T, 4) * 2 - 1
    def wm_step():
        from tensordict import TensorDict
        losses = loss_fn(TensorDict({"pixels": seq_px, "action": seq_a}, [B, T]))
        loss = sum(v for k, v in losses.items() if k.startswith("loss_"))
        opt.zero_grad(); loss.backward(); opt.step()
    res = {}
    for name, fn, n in (("cyclegan", cg_step, cg_steps), ("world_model", wm_step, wm_steps)):
        fn(); fn()  # warm-up
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        res[name] = (time.perf_counter() - t0) / n
    print(json.dumps(res))
""")

COMPETITOR = textwrap.dedent("""
    import torch
    torch.set_num_threads(1)
    a = torch.randn(512, 512)
    while True:
        a = torch.tanh(a @ a) * 0.5
""")


def cell(threads: int, competitor: bool, cg_steps: int, wm_steps: int) -> dict:
    rival = (subprocess.Popen([sys.executable, "-c", COMPETITOR]) if competitor else None)
    try:
        if rival is not None:
            time.sleep(1.0)  # let it take its core
        out = subprocess.run([sys.executable, "-c", WORKER, str(threads), str(cg_steps),
                              str(wm_steps)], capture_output=True, text=True, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        if rival is not None:
            rival.kill()
            rival.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cyclegan-steps", type=int, default=20)
    parser.add_argument("--world-model-steps", type=int, default=50)
    args = parser.parse_args()
    from avid_rl.threads import available_cpus

    share = available_cpus()
    rows = []
    for threads in sorted({1, share}):
        for competitor in (False, True):
            r = cell(threads, competitor, args.cyclegan_steps, args.world_model_steps)
            rows.append({"threads": threads, "competitor": competitor, **r})
            print(f"threads={threads} competitor={'yes' if competitor else 'no '}: "
                  f"CycleGAN {r['cyclegan']:.3f} s/step, world model {r['world_model']:.3f} "
                  f"s/step", flush=True)
    base = {(r["threads"], r["competitor"]): r for r in rows}
    for threads in sorted({1, share}):
        alone, shared = base[(threads, False)], base[(threads, True)]
        print(f"threads={threads}: slow-down with one competitor: CycleGAN "
              f"{shared['cyclegan'] / alone['cyclegan']:.2f}x, world model "
              f"{shared['world_model'] / alone['world_model']:.2f}x")
    dest = Path("outputs/bench/threads.json")
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(json.dumps({"available_cpus": share, "rows": rows}, indent=2))
    print(f"wrote {dest}. Rerun: PYTHONPATH=. .venv/bin/python benchmarks/bench_threads.py")


if __name__ == "__main__":
    main()

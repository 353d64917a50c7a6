"""Can any classifier tell cup retrieval's stage 1 (the handle held) from the frames beside
it? The ceiling per camera, and on the robot's own online frames.

Run: MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_handle_ceiling.py
     [--episodes 300] [--steps 1500] [--cameras lab mid22 zoom pitch30] [--handle-grasp between]
     [--sim KEY=VALUE ..]  (more task keyword arguments, e.g. handle_rgba=[0.1,0.8,0.2])
     [--train-runs DIR.. --test-runs DIR.. [--labels 0 10 40 160] -- HYDRA_OVERRIDES]

AVID stops a stage when C_i passes alpha on what the camera shows, so a grasp that no
classifier on 64x64 pixels can tell from its near misses bounds every AVID variant. Two
parts; the simulator's predicate and tcp only label the frames here (a diagnostic, never
AVID's reward):

* **Per camera** (always): scripted robot approaches to the drawer handle whose grasp point
  is offset by up to 3 cm on each axis in 70 % of the episodes (the fingers close beside the
  handle, in front of it, under it) and exact in the rest, recorded until the pull starts.
  A frame is *held* where stage 1's predicate holds, a *near miss* where it does not and the
  tcp is within 5 cm of the handle. The world model's conv encoder (the architecture AVID's
  latent comes from) is trained supervised on 80 % of the episodes to predict held (batches:
  half held, a quarter near misses, a quarter other frames) and scored on the rest: ROC AUC
  held vs near miss, recall and near-miss false-positive rate at p = 0.5. Cameras: the
  lab's framing, the same aimed at the handle with an 18 deg lens (``zoom``) or between the
  two with a 22 deg lens (``mid22``), and the lab's swung to 30 deg down
  (``task.sim.camera_*`` probes, docs/sim.md; ``bench_framing_coverage.py`` says what each
  keeps in view).
* **On finished runs** (``--train-runs`` / ``--test-runs``: main-job run folders of the
  overrides' config; their online frames): the same supervised ceiling on the robot's own
  frames, from pixels (the conv encoder) and from the latent of the overrides' world model
  (an MLP with one hidden layer of 64, like C_i's), trained on the train runs' frames and
  scored on the test runs'; then AVID's own C_1 (the classifiers phase, before Algorithm 1)
  on the test frames, and again after ``N`` oracle labels for each ``--labels`` value: N
  held frames added as positives and N near misses as negatives, drawn at random from the
  train runs, and C_1 refitted the way a retraining does (``classifier_steps``, a fresh
  head when ``classifier_restart``). The loop's own answers come at C_1's peaks instead of
  at random, so this is what labels buy, not what the loop does with them.

Figures: docs/diagnose.md, "Cup retrieval: what a classifier can see at the handle" and
"Cup retrieval: the grasp in pixels, and a camera nearer the handle".
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from bench_scripted_success import sim_kwargs  # this folder is on sys.path as a script

import avid_rl  # noqa: F401  (torch before dm_control)

GRIP = 3  # the grip's index in the Sawyer's action (> 0 closes)
NEAR = 0.05  # a near miss: predicate false, tcp this close to the handle (m)
HOOK = 0.95  # finger closure above this while held: fingers closed on each other
OFFSET = 0.03  # grasp-point offsets up to this on each axis (m) ...
OFFSET_SHARE = 0.7  # ... in this share of the episodes
CAMERAS = {
    "lab": {},
    "zoom": {"camera_target": [-0.2, 0.03, 0.08], "camera_fovy": 18.0},
    # between the two: the scripted demos' tcp in view in 96 % of their frames, the random
    # data's in 45 % (bench_framing_coverage.py)
    "mid22": {"camera_target": [-0.13, 0.05, 0.09], "camera_fovy": 22.0},
    "pitch30": {"camera_pitch": 30.0},
}
STRICT_FPR = 0.05


def handle_approaches(sim: dict, episodes: int, seed: int) -> dict[str, torch.Tensor]:
    """Scripted approaches to the handle with offset grasp points, recorded until the pull
    starts; per frame: pixels, held, the tcp's distance to the handle, the episode, the
    finger closure and whether the episode's grasp point was offset."""
    from avid_rl.sim import make_composer_env
    from avid_rl.sim.scripted import ScriptedController

    env = make_composer_env("cup_retrieval", random_state=np.random.RandomState(seed), **sim)
    pixels, held, dist, episode, closure, offset_ep = [], [], [], [], [], []
    for ep in range(episodes):
        ts = env.reset()
        ctrl = ScriptedController("cup_retrieval", rng=seed + ep)
        ctrl.reset(env)
        rng = np.random.RandomState(seed + 100_000 + ep)
        offset = rng.uniform(-OFFSET, OFFSET, 3) * (rng.rand() < OFFSET_SHARE)
        ctrl.set_offset("at handle", offset)  # where the fingers close
        for _ in range(40):
            ts = env.step(ctrl.act(ts))
            if ctrl.waypoint == "pull":
                break
            state = env.task.privileged_state(env.physics)
            pixels.append(np.asarray(ts.observation["pixels"]).copy())
            held.append(bool(env.task.stage_predicates(env.physics)[0]))
            dist.append(float(np.linalg.norm(state["ee_pos"] - state["handle_pos"])))
            episode.append(ep)
            closure.append(float(state["grip"][0]))
            offset_ep.append(bool(np.any(offset)))
    env.close()
    return {"pixels": torch.from_numpy(np.stack(pixels)), "held": torch.tensor(held),
            "dist": torch.tensor(dist), "episode": torch.tensor(episode),
            "closure": torch.tensor(closure), "offset": torch.tensor(offset_ep)}


def hook_share(data: dict[str, torch.Tensor], mask: torch.Tensor | None = None) -> dict:
    """Held frames whose fingers are closed on each other (closure > 0.95): the pads touch
    the bar from outside, a hook, not the bar between the fingers (closure ~0.78, what the
    scripted grasp and the oracle's instruction images show)."""
    held = data["held"] if mask is None else data["held"] & mask
    c = data["closure"][held]
    return {"held": int(held.sum()), "hook_share": round(float((c > HOOK).float().mean()), 3)
            if len(c) else None,
            "closure_median": round(float(c.median()), 3) if len(c) else None}


def hook_recalls(p: torch.Tensor, data: dict[str, torch.Tensor], at: float) -> list:
    """Recall at ``at`` on the held frames that are hooks, and on those with the bar between
    the fingers (``None`` where there are none)."""
    hook = data["held"] & (data["closure"] > HOOK)
    return [round(float((p[m] > at).float().mean()), 3) if m.any() else None
            for m in (hook, data["held"] & ~hook)]


def online_frames(runs: list[str]) -> dict[str, torch.Tensor]:
    """The online frames of finished runs: pixels, held (stage 1's predicate), the tcp's
    distance to the handle, the segment (attempt or reset) and its goal stage, the finger
    closure and the grip command that led to the frame."""
    from avid_rl.data.storage import load_frames
    from avid_rl.learning.stagewise import DATA_DIR

    pixels, held, dist, segment, goal, closure, last_grip = [], [], [], [], [], [], []
    n_segments = 0
    for run in runs:
        chunks = sorted((Path(run) / "train" / DATA_DIR).glob("chunk_*"))
        if not chunks:
            where = str(Path(run) / "train" / DATA_DIR)
            raise FileNotFoundError(f"no online frames under {where!r}")
        for chunk in chunks:
            f, _ = load_frames(chunk)
            pixels.append(f["pixels"].clone())
            held.append(f["state", "predicates"][:, 0].clone().bool())
            dist.append((f["state", "ee_pos"] - f["state", "handle_pos"]).norm(dim=-1).clone())
            # a segment: one attempt or reset (a run of one goal stage within a chunk)
            key = f["episode"].flatten() * 100 + f["stage"].flatten()
            start = torch.ones(len(key), dtype=torch.long)
            start[1:] = (key[1:] != key[:-1]).long()
            segment.append(torch.cumsum(start, 0) + n_segments)
            n_segments = int(segment[-1][-1])
            goal.append(f["stage"].flatten().clone())
            closure.append(f["state", "grip"].flatten().clone())
            # the grip command that led to each frame (a frame's stored action is the one
            # taken from it; a chunk's first frame keeps its own)
            grip = f["action"][:, GRIP].clone()
            last_grip.append(torch.cat([grip[:1], grip[:-1]]))
    return {"pixels": torch.cat(pixels), "held": torch.cat(held), "dist": torch.cat(dist),
            "segment": torch.cat(segment), "goal": torch.cat(goal),
            "closure": torch.cat(closure), "last_grip": torch.cat(last_grip)}


def closed_at_handle(data: dict[str, torch.Tensor]) -> dict:
    """Near misses that look held: tcp within 2 cm of the handle, fingers closed (> 0.95).
    How many, and the share whose last grip command opened (the predicate needs it to
    close, the fingers have not moved yet)."""
    m = ~data["held"] & (data["dist"] < 0.02) & (data["closure"] > 0.95)
    return {"frames": int(m.sum()), "of_near_misses": int(near_misses(data).sum()),
            "last_command_open": round(float((data["last_grip"][m] <= 0).float().mean()), 3)
            if m.any() else None}


def approach_exposure(data: dict[str, torch.Tensor], fprs: tuple[float, ...] = (0.25, 0.14, 0.05)
                      ) -> dict:
    """How many near misses a forward attempt at stage 1 passes before it first holds the
    handle (over the attempts that hold it), and the share of those approaches a
    stop rule with per-frame near-miss false-positive rate f would leave unstopped if its
    errors were independent frame to frame: mean of (1 - f)^n."""
    near = near_misses(data)
    counts = []
    attempts = torch.unique(data["segment"][data["goal"] == 1])
    for seg in attempts:
        m = data["segment"] == seg
        held = torch.nonzero(data["held"][m]).flatten()
        if len(held):
            counts.append(int(near[m][:int(held[0])].sum()))
    n = torch.tensor(counts, dtype=torch.float64)
    return {"attempts": len(attempts), "attempts_holding": len(counts),
            "near_misses_before_hold": {"median": float(n.median()),
                                        "mean": round(float(n.mean()), 2),
                                        "p90": float(torch.quantile(n, 0.9))},
            "unstopped_share": {str(f): round(float(((1 - f) ** n).mean()), 3) for f in fprs}}


def near_misses(data: dict[str, torch.Tensor]) -> torch.Tensor:
    return ~data["held"] & (data["dist"] < NEAR)


def fit_supervised(net: torch.nn.Module, x: torch.Tensor, held: torch.Tensor,
                   near: torch.Tensor, steps: int, seed: int = 0) -> torch.nn.Module:
    """Train ``net`` (x -> logit) with batches of 32 held, 16 near misses, 16 others."""
    g = torch.Generator().manual_seed(seed)
    groups = [torch.nonzero(m).flatten() for m in (held, near, ~held)]
    if any(len(i) == 0 for i in groups):
        raise ValueError("need held frames, near misses and other frames to train on")
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    y = torch.cat([torch.ones(32), torch.zeros(32)])
    for _ in range(steps):
        b = torch.cat([i[torch.randint(len(i), (k,), generator=g)]
                       for i, k in zip(groups, (32, 16, 16), strict=True)])
        loss = F.binary_cross_entropy_with_logits(net(x[b]).reshape(-1), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return net


def scored(p: torch.Tensor, held: torch.Tensor, near: torch.Tensor, at: float = 0.5) -> dict:
    """ROC AUC held vs near misses; recall and false-positive rates at ``at``; recall at
    the threshold that passes ``STRICT_FPR`` of the near misses (a stop rule that rarely
    stops beside the handle)."""
    from bench_camera_ceiling import rank_auc  # this folder is on sys.path as a script

    both = held | near
    strict = float(torch.quantile(p[near].double(), 1 - STRICT_FPR))
    return {"held": int(held.sum()), "near_misses": int(near.sum()),
            "auc_held_vs_near": round(rank_auc(p[both], held[both]), 3),
            "threshold": at,
            "recall": round(float((p[held] > at).float().mean()), 3),
            "near_miss_fpr": round(float((p[near] > at).float().mean()), 3),
            "other_fpr": round(float((p[~held & ~near] > at).float().mean()), 4),
            f"recall_at_near_miss_fpr_{STRICT_FPR}": round(float((p[held] > strict)
                                                                 .float().mean()), 3)}


def pixel_net(seed: int = 0) -> torch.nn.Module:
    """The world model's conv encoder with one output: its mean is the logit."""
    from avid_rl.world_model.model import ConvEncoder

    torch.manual_seed(seed)
    enc = ConvEncoder(1, 64, 32, 1e-3)

    class Logit(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.enc = enc

        def forward(self, pixels: torch.Tensor) -> torch.Tensor:
            return self.enc(pixels)[0]

    return Logit()


def predict(net: torch.nn.Module, x: torch.Tensor) -> torch.Tensor:
    with torch.no_grad():
        return torch.cat([torch.sigmoid(net(b)).reshape(-1) for b in x.split(512)])


def picture(data: dict[str, torch.Tensor], path: Path, n: int = 6) -> None:
    """Held frames (top row) and near misses (bottom), evenly through the set, 3x."""
    import imageio.v3 as iio

    rows = []
    for mask in (data["held"], near_misses(data)):
        idx = torch.nonzero(mask).flatten()
        rows.append(strip(data["pixels"], idx[torch.linspace(0, len(idx) - 1, n).long()]))
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, np.concatenate(rows, 0))


def strip(pixels: torch.Tensor, idx: torch.Tensor) -> np.ndarray:
    """The frames ``idx`` side by side, each 3x."""
    return np.concatenate([np.kron(pixels[i].numpy(), np.ones((3, 3, 1), np.uint8))
                           for i in idx], 1)


def hardest(data: dict[str, torch.Tensor], p: torch.Tensor, near: torch.Tensor, path: Path,
            n: int = 6) -> list[dict]:
    """The near misses a classifier scores highest (top row) and the held frames it scores
    lowest (bottom), 3x: what it cannot tell apart. Returns the top row's readings."""
    import imageio.v3 as iio

    rows, shown = [], []
    for mask, sign in ((near, 1.0), (data["held"], -1.0)):
        idx = torch.nonzero(mask).flatten()
        idx = idx[(sign * p[idx]).topk(min(n, len(idx))).indices]
        rows.append(strip(data["pixels"], idx))
        shown.append(idx)
    iio.imwrite(path, np.concatenate(rows, 0))
    return [{"p": round(float(p[i]), 3),
             "tcp_to_handle_cm": round(100 * float(data["dist"][i]), 1),
             "closure": round(float(data["closure"][i]), 2),
             "last_grip_command": round(float(data["last_grip"][i]), 2)} for i in shown[0]]


def per_camera(args: argparse.Namespace) -> dict:
    out = {}
    for cam in args.cameras:
        t0 = time.time()
        sim = {**CAMERAS[cam], "handle_grasp": args.handle_grasp, **args.sim}
        data = handle_approaches(sim, args.episodes, args.seed)
        train = data["episode"] < int(0.8 * args.episodes)
        near = near_misses(data)
        net = fit_supervised(pixel_net(), data["pixels"][train], data["held"][train],
                             near[train], args.steps)
        test = ~train
        out[cam] = {**scored(predict(net, data["pixels"][test]), data["held"][test],
                             near[test]), "frames": len(train), "seconds": round(time.time() - t0),
                    "exact_grasps": hook_share(data, ~data["offset"]),
                    "offset_grasps": hook_share(data, data["offset"])}
        suffix = "" if args.handle_grasp == "contact" else f"_{args.handle_grasp}"
        suffix += "".join(f"_{key}" for key in args.sim)
        picture(data, Path(args.png_dir) / f"handle_ceiling_{cam}{suffix}.png")
        print(f"camera {cam}: {json.dumps(out[cam])}", flush=True)
    return out


def on_runs(args: argparse.Namespace) -> dict:
    from hydra import compose, initialize_config_dir

    from avid_rl import config_dir
    from avid_rl.runs.components import build_classifiers
    from avid_rl.runs.phases import encode, trained_components

    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=args.overrides)
    _, _, world_model, clf = trained_components(cfg)
    alpha = float(cfg.algorithm.alpha)
    train, test = online_frames(args.train_runs), online_frames(args.test_runs)
    near_tr, near_te = near_misses(train), near_misses(test)
    with torch.no_grad():
        z_tr = torch.cat([encode(world_model, b) for b in train["pixels"].split(512)])
        z_te = torch.cat([encode(world_model, b) for b in test["pixels"].split(512)])
    out: dict = {"train_frames": len(z_tr), "train_held": int(train["held"].sum()),
                 "test_exposure": approach_exposure(test),
                 "test_closed_at_handle": closed_at_handle(test),
                 "train_hooks": hook_share(train), "test_hooks": hook_share(test)}
    print(f"online grips: train {json.dumps(out['train_hooks'])}, test "
          f"{json.dumps(out['test_hooks'])}", flush=True)
    print(f"test runs' approaches: {json.dumps(out['test_exposure'])}; near misses that "
          f"look held: {json.dumps(out['test_closed_at_handle'])}", flush=True)
    t0 = time.time()
    net = fit_supervised(pixel_net(), train["pixels"], train["held"], near_tr, args.steps)
    p_pixels = predict(net, test["pixels"])
    out["pixels_supervised"] = scored(p_pixels, test["held"], near_te)
    out["pixels_supervised"]["recall_hooks_vs_bar_between"] = hook_recalls(p_pixels, test, 0.5)
    out["pixels_supervised"]["seconds"] = round(time.time() - t0)
    out["pixels_supervised"]["hardest_near_misses"] = hardest(
        test, p_pixels, near_te, Path(args.png_dir) / "handle_ceiling_hardest.png")
    print(f"pixels, supervised: {json.dumps(out['pixels_supervised'])}", flush=True)
    loc, scale = z_tr.mean(0), z_tr.std(0) + 1e-6
    torch.manual_seed(0)
    mlp = torch.nn.Sequential(torch.nn.Linear(z_tr.shape[1], 64), torch.nn.ReLU(),
                              torch.nn.Linear(64, 1))
    fit_supervised(mlp, (z_tr - loc) / scale, train["held"], near_tr, 2 * args.steps)
    out["latent_supervised"] = scored(predict(mlp, (z_te - loc) / scale), test["held"], near_te)
    print(f"latent, supervised: {json.dumps(out['latent_supervised'])}", flush=True)
    state = clf.state_dict()
    steps = int(cfg.algorithm.retrain.classifier_steps)
    restart = bool(cfg.algorithm.retrain.classifier_restart)
    held_i = torch.nonzero(train["held"]).flatten()
    near_i = torch.nonzero(near_tr).flatten()
    out["avid_c1"] = {}
    for n in args.labels:
        g = torch.Generator().manual_seed(n)
        c1 = build_classifiers(cfg)
        c1.load_state_dict(state)
        if n:
            yes = held_i[torch.randperm(len(held_i), generator=g)[:n]]
            no = near_i[torch.randperm(len(near_i), generator=g)[:n]]
            c1.add_positives(1, train["pixels"][yes])
            c1.add_negatives(1, train["pixels"][no])
            c1.fit(lambda px: encode(world_model, px), steps=steps, stages=[1], restart=restart)
        with torch.no_grad():
            p = c1.prob(z_te, 1)
        out["avid_c1"][n] = scored(p, test["held"], near_te, alpha)
        out["avid_c1"][n]["recall_hooks_vs_bar_between"] = hook_recalls(p, test, alpha)
        print(f"AVID's C_1 + {n} labels of each kind: {json.dumps(out['avid_c1'][n])}", flush=True)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--steps", type=int, default=1500, help="supervised training steps")
    p.add_argument("--seed", type=int, default=50000, help="probe scenes (not an eval seed)")
    p.add_argument("--cameras", nargs="*", default=list(CAMERAS), choices=list(CAMERAS))
    p.add_argument("--handle-grasp", default="contact", choices=("contact", "between"),
                   help="stage 1's predicate for the per-camera part (task.sim.handle_grasp): "
                        "with between, hooks are near misses")
    p.add_argument("--sim", nargs="*", default=[], metavar="KEY=VALUE",
                   help="more task keyword arguments for the per-camera part, e.g. "
                        "handle_rgba=[0.1,0.8,0.2] (task.sim.KEY=VALUE)")
    p.add_argument("--png-dir", default="outputs/bench")
    p.add_argument("--train-runs", nargs="*", default=[])
    p.add_argument("--test-runs", nargs="*", default=[])
    p.add_argument("--labels", type=int, nargs="*", default=[0, 10, 40, 160])
    p.add_argument("overrides", nargs="*", help="with --train-runs: the runs' Hydra overrides")
    args = p.parse_args()
    args.sim = sim_kwargs(p, args.sim)
    if bool(args.train_runs) != bool(args.test_runs):
        p.error("--train-runs and --test-runs go together")
    result = {"per_camera": per_camera(args) if args.cameras else {}}
    if args.train_runs:
        result["on_runs"] = on_runs(args)
    print(json.dumps(result))
    print("rerun: MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_handle_ceiling.py "
          "[--train-runs .. --test-runs .. -- <the runs' overrides>]")


if __name__ == "__main__":
    main()

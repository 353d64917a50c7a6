"""Does the world model predict the push? The cup knocked over, read from its rollouts.

Rung 2 knocks the cup over in about half its trials (docs/diagnose.md): the planner steers
the fingers into the cup as if nothing would happen. This asks whether the latent dynamics
know better. In random robot episodes, each episode in which the free cup is knocked over
(its axis past 60 degrees, ``TOPPLED_COS``: what rung 2 counts as knocked over, never held
before) is an *event*, at the frame its tilt first passes 15 degrees. From
``--lead`` frames before it, the model encodes the frame and rolls the recorded actions
open-loop for ``--lead + --after`` steps. An MLP probe, fit on the training episodes'
encoded frames, reads "the cup has fallen" (its axis z below ``TOPPLED_COS``) from each
latent. Per step relative to the event it prints how often the truth, the encoded frame
(the probe's ceiling) and the prediction say "fallen", and the same for *near misses*:
windows in which the fingers come within ``--near`` of the cup and it stays upright (what
a model that always predicts a fall would get wrong).

It does so on the world model's held-out episodes, on ``--new-episodes`` random episodes
recorded now in the settings that start the fingers at the cup (``NEAR_CUP_SETTINGS``,
seeds from ``NEW_SEED``, which the model never saw) and on its training episodes
(optimistic). A second probe, fit on the even new episodes too, reads the odd ones' knocks:
whether the latent holds them and only the probe fitted elsewhere misses them.
``--pixel-steps N`` trains the world model's conv encoder supervised on the pixels to the
cup's axis (training and even new episodes) and reads the same knocks from the frames:
what the frames hold, the latent's ceiling. It writes
a PNG of the rates on the new episodes (``--out``) and a strip of true and predicted
frames of their first events. It reads the simulator's state: a
diagnostic only.

    MUJOCO_GL=egl PYTHONPATH=benchmarks:. .venv/bin/python \
        benchmarks/bench_contact_prediction.py [--lead 2 --after 4] -- task=coffee \
        threads=2 [overrides]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

import avid_rl  # noqa: F401  (torch before dm_control)

STRIP_EVENTS = 3
NEAR_CUP_SETTINGS = ("gripper_around_cup", "hover_over_cup")
NEW_SEED = 70_000


def new_episodes(cfg, n: int):
    """``n`` smooth-random robot episodes of the random data's length, alternating the
    settings that start the open fingers at the cup, on seeds the collection never used."""
    from avid_rl import keys
    from avid_rl.data.collect import SmoothRandomPolicy, record_episode
    from avid_rl.envs.avid_env import make_env

    envs = [make_env(cfg, "robot", setting=s) for s in NEAR_CUP_SETTINGS]
    episodes = []
    for e in range(n):
        ep = record_episode(envs[e % len(envs)], SmoothRandomPolicy(np.random.default_rng(
            NEW_SEED + e)), int(cfg.data.robot_random.steps), NEW_SEED + e)
        ep.set(keys.EPISODE, torch.full((ep.shape[0],), e, dtype=torch.int64))
        episodes.append(ep)
    return torch.cat(episodes)


def falls(frames):
    """Per episode whose cup starts up and later falls over (past ``TOPPLED_COS``): (its
    first frame, its end, the first fallen frame, whether the cup was held before it, i.e.
    dropped rather than knocked over), and the cup's axis z of all frames."""
    from avid_rl import keys
    from avid_rl.data.storage import episode_bounds
    from avid_rl.sim.tasks import TOPPLED_COS

    st = frames.get(keys.STATE)
    up = st.get("cup_upright").flatten()
    held = st.get("cup_grasped").flatten() > 0.5
    out = []
    for lo, hi in episode_bounds(frames.get(keys.EPISODE)):
        fallen = (up[lo:hi] < TOPPLED_COS).nonzero().flatten()
        if len(fallen) and up[lo] >= TOPPLED_COS:
            f = lo + int(fallen[0])
            out.append((lo, hi, f, bool(held[lo:f].any())))
    return out, up


def topple_events(frames, lead: int, after: int) -> list[int]:
    """Per episode in which the free cup is knocked over (never held before it falls past
    ``TOPPLED_COS``): the frame its tilt first passes 15 degrees, the push's first sign,
    where ``lead`` frames before and ``after`` frames after it lie inside the episode."""
    from avid_rl.sim.tasks import UPRIGHT_COS

    found, up = falls(frames)
    out = []
    for lo, hi, f, dropped in found:
        if dropped or up[lo] < UPRIGHT_COS:
            continue
        t = lo + int((up[lo:f + 1] < UPRIGHT_COS).nonzero().flatten()[0])
        if t - lead >= lo and t + after < hi:
            out.append(t)
    return out


def fall_counts(frames) -> dict[str, int]:
    """Episodes, and in how many the cup falls over: knocked over while it stood free (never
    held before the fall) or after it was held (dropped)."""
    from avid_rl import keys
    from avid_rl.data.storage import episode_bounds

    found, _ = falls(frames)
    dropped = sum(d for *_, d in found)
    return {"episodes": len(episode_bounds(frames.get(keys.EPISODE))),
            "knocked_over": len(found) - dropped, "dropped": dropped}


def near_misses(frames, lead: int, after: int, near: float, limit: int) -> list[int]:
    """Centre indices of windows (``lead`` before, ``after`` after) inside an episode in which
    the cup stays up and free and the tcp comes within ``near`` (m, xy) of it at the centre."""
    from avid_rl import keys
    from avid_rl.data.storage import episode_bounds
    from avid_rl.sim.tasks import UPRIGHT_COS

    st = frames.get(keys.STATE)
    up = st.get("cup_upright").flatten() >= UPRIGHT_COS
    free = st.get("cup_grasped").flatten() < 0.5
    dist = (st.get("ee_pos")[:, :2] - st.get("cup_pos")[:, :2]).norm(dim=-1)
    out = []
    for lo, hi in episode_bounds(frames.get(keys.EPISODE)):
        for t in range(lo + lead, hi - after):
            window = slice(t - lead, t + after + 1)
            if dist[t] <= near and bool(up[window].all()) and bool(free[window].all()):
                out.append(t)
                break  # one a episode: windows of one episode are not independent
        if len(out) >= limit:
            break
    return out


def rates(model, frames, centres: list[int], lead: int, after: int, probe) -> dict:
    """Per step -lead..after: the share of windows whose truth / encoded frame / open-loop
    prediction (from step -lead) reads "fallen"."""
    from avid_rl import keys
    from avid_rl.sim.tasks import TOPPLED_COS

    idx = torch.tensor(centres)[:, None] + torch.arange(-lead, after + 1)[None]
    pixels = frames.get(keys.PIXELS)
    px = pixels[idx.flatten()].reshape(*idx.shape, *pixels.shape[1:])
    act = frames.get(keys.ACTION)[idx.flatten()].reshape(*idx.shape, -1).float()
    up = frames.get(keys.STATE).get("cup_upright").flatten()[idx]
    with torch.no_grad():
        z_enc = model.encode(px.flatten(0, 1))[0].reshape(*idx.shape, -1)
        z_pred = model.open_loop(px[:, 0], act[:, :-1])
        read_enc = probe(z_enc.flatten(0, 1)).reshape(idx.shape) < TOPPLED_COS
        read_pred = probe(z_pred.flatten(0, 1)).reshape(idx.shape) < TOPPLED_COS
    return {"windows": len(centres),
            "truth": (up < TOPPLED_COS).float().mean(0).tolist(),
            "encoded": read_enc.float().mean(0).tolist(),
            "predicted": read_pred.float().mean(0).tolist(),
            "pixels": px, "z_pred": z_pred}


def plot(result: dict, lead: int, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.arange(-lead, len(result["events"]["truth"]) - lead)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    for ax, name, title in ((axes[0], "events", "the cup falls at step 0"),
                            (axes[1], "near_misses", "fingers near, the cup stays up")):
        r = result[name]
        for key, style in (("truth", "k-"), ("encoded", "b--o"), ("predicted", "r-s")):
            ax.plot(steps, r[key], style, label={"truth": "simulator",
                                                 "encoded": "probe on the encoded frame",
                                                 "predicted": "probe on the open-loop "
                                                              f"prediction from step {-lead}"}[key])
        ax.set_title(f"{title} ({r['windows']} windows)")
        ax.set_xlabel("step (relative to the fall / the fingers near)")
        ax.axvline(0, color="grey", lw=0.5)
    axes[0].set_ylabel('share read as "the cup has fallen"')
    axes[0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--lead", type=int, default=2, help="steps rolled out before the fall")
    parser.add_argument("--after", type=int, default=4, help="steps rolled out after it")
    parser.add_argument("--near", type=float, default=0.06,
                        help="near misses: the tcp this close to the cup (m, xy)")
    parser.add_argument("--new-episodes", type=int, default=200,
                        help="random episodes to record now at the cup (0: none)")
    parser.add_argument("--pixel-steps", type=int, default=0,
                        help="also train the conv encoder supervised on pixels -> the cup's "
                             "axis for this many steps: what the frames hold (0: skip)")
    parser.add_argument("--out", default="outputs/bench/contact_prediction.png")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides (after --)")
    args = parser.parse_args()
    if args.lead < 1 or args.after < 1:
        parser.error("--lead and --after must be >= 1")

    from bench_latent_probe import fit_probe
    from hydra import compose, initialize_config_dir

    from avid_rl import config_dir, keys
    from avid_rl.data.preview import image_grid
    from avid_rl.runs.phases import (
        collect_phase,
        load_dataset,
        world_model_phase,
        world_model_split,
    )
    from avid_rl.runs.phases import encode as encode_means
    from avid_rl.world_model.train import load_world_model

    start = time.time()
    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=["preset=quick", *args.overrides])
    _, data = collect_phase(cfg)
    model = load_world_model(world_model_phase(cfg, data)["model"])
    model.eval()
    train, held = world_model_split(load_dataset(data, "robot_random"))
    z_train = encode_means(model, train.frames.get(keys.PIXELS))
    upright = train.frames.get(keys.STATE).get("cup_upright").float().reshape(len(train), 1)
    probe_net = fit_probe(z_train, upright)

    def probe(z: torch.Tensor) -> torch.Tensor:
        return probe_net(z).flatten()

    result: dict = {"command": " ".join([".venv/bin/python", *sys.argv])}
    splits = {"held_out": held.frames}
    if args.new_episodes:
        splits["new"] = new_episodes(cfg, args.new_episodes)
    splits["train"] = train.frames
    for split, frames in splits.items():
        counts = fall_counts(frames)
        result.setdefault("falls", {})[split] = counts
        print(f"{split}: {counts['episodes']} episodes; the cup is knocked over in "
              f"{counts['knocked_over']}, dropped from the grip and falls in {counts['dropped']}")
        events = topple_events(frames, args.lead, args.after)
        misses = near_misses(frames, args.lead, args.after, args.near, max(len(events), 50))
        if not events:
            print(f"{split}: no topple event with {args.lead} frames before and {args.after} "
                  f"after in {len(frames)} frames")
            continue
        ev = rates(model, frames, events, args.lead, args.after, probe)
        nm = rates(model, frames, misses, args.lead, args.after, probe) if misses else None
        result[split] = {"events": {k: v for k, v in ev.items() if k not in ("pixels", "z_pred")},
                         "near_misses": ({k: v for k, v in nm.items()
                                          if k not in ("pixels", "z_pred")} if nm else None)}
        print(f"\n{split} episodes: {len(events)} topple events, {len(misses)} near misses "
              f"(tcp within {100 * args.near:.0f} cm, the cup stays up)")
        print("| step | events: truth | encoded | predicted | near misses: encoded | predicted |")
        print("|---|---|---|---|---|---|")
        for j in range(args.lead + args.after + 1):
            miss = (f"{nm['encoded'][j]:.2f} | {nm['predicted'][j]:.2f}" if nm else "– | –")
            print(f"| {j - args.lead:+d} | {ev['truth'][j]:.2f} | {ev['encoded'][j]:.2f} | "
                  f"{ev['predicted'][j]:.2f} | {miss} |")
        if split == "new" and nm:
            plot(result[split], args.lead, Path(args.out))
            with torch.no_grad():
                decoded = model.decode_pixels(ev["z_pred"][:STRIP_EVENTS])
            rows = torch.stack([torch.stack([ev["pixels"][i], decoded[i]])
                                for i in range(min(STRIP_EVENTS, len(events)))]).flatten(0, 1)
            strip = Path(args.out).with_name(Path(args.out).stem + "_strips.png")
            import imageio.v3 as iio

            iio.imwrite(strip, image_grid(rows.numpy()))
            print(f"wrote {args.out} and {strip} (rows: true, predicted, per event)")
    if "new" in splits:
        result["probe_ceiling"] = probe_ceiling(model, splits["new"], z_train, upright, probe,
                                                args.lead, args.after)
        if args.pixel_steps:
            result["pixel_ceiling"] = pixel_ceiling(
                train.frames, splits["new"], args.pixel_steps,
                int(cfg.world_model.build.channels), args.lead, args.after)
    Path(args.out).with_suffix(".json").write_text(json.dumps(result, indent=1))
    print(f"{time.time() - start:.0f} s; rerun: {result['command']}")


def pixel_ceiling(train, new, steps: int, channels: int, lead: int, after: int) -> dict:
    """What the frames themselves hold: the world model's conv encoder trained supervised
    on pixels -> the cup's axis z, on the training episodes and the even new ones, reads the
    odd new episodes' knocks from their true frames (shares read "fallen" per step)."""
    from bench_latent_probe import fit_pixel_probe

    from avid_rl import keys
    from avid_rl.sim.tasks import TOPPLED_COS

    even = new.get(keys.EPISODE) % 2 == 0
    fit, scored = torch.cat([train, new[even]]), new[~even]
    read = fit_pixel_probe(fit.get(keys.PIXELS),
                           fit.get(keys.STATE).get("cup_upright").float().reshape(len(fit), 1),
                           steps, channels)
    events = topple_events(scored, lead, after)
    if not events:
        return {"events": 0}
    idx = torch.tensor(events)[:, None] + torch.arange(-lead, after + 1)[None]
    px = scored.get(keys.PIXELS)[idx.flatten()]
    fallen = (read(px).reshape(idx.shape) < TOPPLED_COS).float().mean(0).tolist()
    truth = (scored.get(keys.STATE).get("cup_upright").flatten()[idx] < TOPPLED_COS
             ).float().mean(0).tolist()
    print(f"  a conv encoder trained supervised on the pixels ({steps} steps) reads "
          f"{fallen[-1]:.2f} (truth {truth[-1]:.2f}) at step +{after}")
    return {"events": len(events), "steps": steps, "truth": truth, "pixels": fallen}


def probe_ceiling(model, new, z_train, upright, probe, lead: int, after: int) -> dict:
    """Whether the latent holds the new scenes' fallen cups and only the probe fails to
    carry over: a second probe also fits the even new episodes' frames, and both read the
    events of the odd ones. Returns the shares read "fallen" per step for each probe."""
    from bench_latent_probe import fit_probe

    from avid_rl import keys
    from avid_rl.runs.phases import encode as encode_means

    even = new.get(keys.EPISODE) % 2 == 0
    fit, scored = new[even], new[~even]
    z_fit = encode_means(model, fit.get(keys.PIXELS))
    up_fit = fit.get(keys.STATE).get("cup_upright").float().reshape(len(fit), 1)
    wider = fit_probe(torch.cat([z_train, z_fit]), torch.cat([upright, up_fit]))
    events = topple_events(scored, lead, after)
    out = {"events": len(events)}
    if not events:
        print("probe ceiling: no knock in the odd new episodes")
        return out
    print(f"\nprobe ceiling, {len(events)} knocks in the odd new episodes (step +{after}): "
          f"truth / encoded / predicted")
    for name, fn in (("training episodes", probe),
                     ("training + even new episodes", lambda z: wider(z).flatten())):
        r = rates(model, scored, events, lead, after, fn)
        out[name] = {k: r[k] for k in ("truth", "encoded", "predicted")}
        print(f"  probe fit on {name}: {r['truth'][-1]:.2f} / {r['encoded'][-1]:.2f} / "
              f"{r['predicted'][-1]:.2f}")
    return out


if __name__ == "__main__":
    main()

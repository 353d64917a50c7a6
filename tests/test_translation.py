"""Contracts of avid_rl.translation on synthetic images (no simulator needed)."""

from __future__ import annotations

import csv
import sys
import types

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torch import nn
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.utils import check_env_specs

import avid_rl  # noqa: F401
from avid_rl import config_dir, keys
from avid_rl.data.storage import save_frames
from avid_rl.testing.paired_scenes import paired_scenes, two_colour
from avid_rl.translation import (
    CycleGAN,
    CycleGANTranslate,
    IdentityTranslator,
    NonFiniteLossError,
    OracleTranslator,
    build_translator,
    fidelity_report,
    instruction_images,
    l1_error,
    load_translator,
    save_instruction_figure,
    train_cyclegan,
)
from avid_rl.translation import train as train_mod
from avid_rl.translation.translators import PAIRED_STATE

torch.set_num_threads(1)
H = 16


class Invert(nn.Module):
    """A known translator: 255 - x (so the test can check where it was applied)."""

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        return 255 - pixels


class PixelEnv(EnvBase):
    """Tiny env emitting random uint8 pixels and a step counter."""

    def __init__(self, size: int = H, batch_size: tuple = ()) -> None:
        super().__init__(batch_size=torch.Size(batch_size))
        bs = self.batch_size
        self.observation_spec = Composite(
            pixels=Bounded(0, 255, shape=(*bs, size, size, 3), dtype=torch.uint8),
            count=Unbounded(shape=(*bs, 1), dtype=torch.int64), shape=bs)
        self.action_spec = Bounded(-1.0, 1.0, shape=(*bs, 4))
        self.reward_spec = Unbounded(shape=(*bs, 1))
        self.size = size
        self.last_raw: list[torch.Tensor] = []

    def _obs(self, count: torch.Tensor) -> TensorDict:
        px = torch.randint(0, 256, (*self.batch_size, self.size, self.size, 3), dtype=torch.uint8)
        self.last_raw.append(px.clone())
        return TensorDict({"pixels": px, "count": count}, batch_size=self.batch_size)

    def _reset(self, tensordict: TensorDict | None = None) -> TensorDict:
        self.last_raw = []
        out = self._obs(torch.zeros(*self.batch_size, 1, dtype=torch.int64))
        out.set("done", torch.zeros(*self.batch_size, 1, dtype=torch.bool))
        out.set("terminated", torch.zeros(*self.batch_size, 1, dtype=torch.bool))
        return out

    def _step(self, tensordict: TensorDict) -> TensorDict:
        out = self._obs(tensordict.get("count") + 1)
        out.set("reward", torch.zeros(*self.batch_size, 1))
        out.set("done", torch.zeros(*self.batch_size, 1, dtype=torch.bool))
        out.set("terminated", torch.zeros(*self.batch_size, 1, dtype=torch.bool))
        return out

    def _set_seed(self, seed: int | None) -> None:
        torch.manual_seed(seed or 0)


def test_transform_in_transformed_env_spec_and_values() -> None:
    env = TransformedEnv(PixelEnv(), CycleGANTranslate(Invert()))
    check_env_specs(env)
    spec = env.observation_spec["pixels"]
    assert spec.dtype == torch.uint8 and spec.shape == (H, H, 3)
    assert isinstance(spec, Bounded) and int(spec.space.high.max()) == 255
    td = env.rollout(3)
    raw = env.base_env.last_raw
    assert torch.equal(td["pixels"][0], 255 - raw[0])  # reset went through _reset
    for t in range(3):  # every step went through _call
        assert torch.equal(td["next", "pixels"][t], 255 - raw[t + 1])


def test_transform_new_key_batched_env_and_forward() -> None:
    base = PixelEnv(batch_size=(2,))
    env = TransformedEnv(base, CycleGANTranslate(Invert(), out_keys=["robot_pixels"],
                                                 batch_size=1))
    check_env_specs(env)
    spec = env.observation_spec
    assert spec["robot_pixels"].shape == spec["pixels"].shape == (2, H, H, 3)
    assert spec["robot_pixels"].dtype == torch.uint8
    td = env.reset()
    assert torch.equal(td["robot_pixels"], 255 - td["pixels"])
    # forward on a stored video tensordict [T, H, W, 3] with a leading batch dim
    video = TensorDict({"pixels": torch.randint(0, 256, (2, 5, H, H, 3), dtype=torch.uint8)},
                       batch_size=[2, 5])
    out = CycleGANTranslate(Invert())(video.clone())
    assert torch.equal(out["pixels"], 255 - video["pixels"])
    with pytest.raises(ValueError, match="uint8"):
        CycleGANTranslate(Invert())(TensorDict({"pixels": torch.zeros(2, H, H, 3)}, [2]))


def test_cyclegan_transform_no_grad_and_shapes() -> None:
    model = CycleGAN(ngf=4, ndf=4, n_blocks=1, image_size=H).eval()
    env = TransformedEnv(PixelEnv(), CycleGANTranslate(model))
    check_env_specs(env)
    td = env.rollout(2)
    assert td["next", "pixels"].dtype == torch.uint8 and not td["next", "pixels"].requires_grad
    assert td["next", "pixels"].shape == (2, H, H, 3)


def _tiny_cfg(epochs: int, steps: int = 3, **train: object) -> dict:
    base = dict(epochs=epochs, decay_start=1, steps_per_epoch=steps, batch_size=2,
                sample_count=2, bf16=False, log_every=1,
                augmentation=dict(shift=1, brightness=0.05, contrast=0.05))
    base.update(train)
    return {"build": dict(ngf=4, ndf=4, n_blocks=1, n_layers_d=2, image_size=H), "train": base}


def test_checkpoint_round_trip_and_resume_matches_straight_run(tmp_path) -> None:
    human, robot = paired_scenes(6, H, seed=0)
    straight = train_cyclegan(human, robot, _tiny_cfg(2), tmp_path / "a", progress=False)

    first = train_cyclegan(human, robot, _tiny_cfg(1), tmp_path / "b", progress=False)
    state = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=True)
    assert state["epoch"] == 1 and state["step"] == 3
    for k in ("model", "opt_G", "opt_D", "sched_G", "sched_D", "rng", "pool_X", "config"):
        assert k in state
    loaded = load_translator(tmp_path / "b")
    assert torch.equal(loaded(human), first(human))

    resumed = train_cyclegan(human, robot, _tiny_cfg(2), tmp_path / "b", progress=False)
    state = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=True)
    assert state["epoch"] == 2 and state["step"] == 6
    for name, p in straight.state_dict().items():
        assert torch.allclose(p, resumed.state_dict()[name], atol=1e-6), name
    assert (tmp_path / "b" / "samples" / "epoch_001.png").is_file()
    assert (tmp_path / "b" / "samples" / "epoch_002.png").is_file()
    scalars = tmp_path / "b" / "cyclegan" / "scalars" / "cyclegan"
    rows = (scalars / "loss_G.csv").read_text().splitlines()
    assert [int(r.split(",")[0]) for r in rows] == [1, 2, 3, 4, 5, 6]
    # same out_dir, other network: refuse rather than mix weights
    other = _tiny_cfg(3)
    other["build"]["ngf"] = 8
    with pytest.raises(ValueError, match="another out_dir"):
        train_cyclegan(human, robot, other, tmp_path / "b", progress=False)


def test_non_finite_loss_stops_and_keeps_last_good_checkpoint(tmp_path, monkeypatch) -> None:
    human, robot = paired_scenes(4, H, seed=1)
    train_cyclegan(human, robot, _tiny_cfg(1), tmp_path, progress=False)
    good = torch.load(tmp_path / "checkpoint.pt", weights_only=True)

    def nan_loss(pred: torch.Tensor, real: bool) -> torch.Tensor:
        return pred.float().mean() * float("nan")

    monkeypatch.setattr(train_mod, "lsgan_loss", nan_loss)
    with pytest.raises(NonFiniteLossError, match=r"diverged at epoch 2.*after epoch 1\) is kept"):
        train_cyclegan(human, robot, _tiny_cfg(2), tmp_path, progress=False)
    kept = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert kept["epoch"] == 1
    for k, v in good["model"].items():
        assert torch.equal(v, kept["model"][k])


def test_bad_inputs_are_named() -> None:
    human, robot = paired_scenes(2, H)
    with pytest.raises(ValueError, match="robot"):
        train_cyclegan(human, robot.float(), _tiny_cfg(1), "unused", progress=False)
    with pytest.raises(ValueError, match="unknown train option 'epoch'"):
        train_cyclegan(human, robot, {"train": {"epoch": 1}}, "unused", progress=False)
    with pytest.raises(ValueError, match="image_size"):
        train_cyclegan(human, robot, {"build": {"image_size": 64}}, "unused", progress=False)


def test_cyclegan_learns_two_colour_domain(tmp_path) -> None:
    """Honest learning check: 150 unpaired steps cut the error to the true pair by > 4x."""
    human, robot = two_colour(64, 24, seed=0)
    test_h, test_r = two_colour(32, 24, seed=1)
    cfg = {"build": dict(ngf=8, ndf=8, n_blocks=1, n_layers_d=2, image_size=24),
           "train": dict(epochs=2, decay_start=2, steps_per_epoch=75, batch_size=4, lr=1e-3,
                         augmentation=dict(shift=0, brightness=0, contrast=0),
                         sample_count=4, bf16=False)}
    torch.manual_seed(0)
    untrained = train_mod.build_cyclegan(train_mod.resolve_config(cfg)["build"])
    before = l1_error(untrained(test_h), test_r)
    identity = l1_error(test_h, test_r)
    # unpaired: shuffle the human side so no pairing leaks into training
    model = train_cyclegan(human[torch.randperm(64)], robot, cfg, tmp_path, progress=False)
    after = l1_error(model(test_h), test_r)
    assert after < 0.25 * min(before, identity), (before, identity, after)


def _demo_frames(episodes: int = 2, steps: int = 6, stage_steps: tuple = (2, 4)) -> TensorDict:
    n = episodes * steps
    instruction = torch.full((n,), -1)
    for e in range(episodes):
        instruction[e * steps] = 0
        for i, t in enumerate(stage_steps, start=1):
            instruction[e * steps + t] = i
    return TensorDict({
        keys.PIXELS: torch.randint(0, 256, (n, H, H, 3), dtype=torch.uint8),
        keys.EPISODE: torch.arange(episodes).repeat_interleave(steps),
        keys.STEP: torch.arange(steps).repeat(episodes),
        keys.INSTRUCTION: instruction,
        keys.ACTION: torch.zeros(n, 4),
    }, batch_size=[n])


def test_instruction_images_and_figure(tmp_path) -> None:
    frames = _demo_frames()
    images = instruction_images(frames, Invert())
    assert sorted(images) == [0, 1, 2]
    for i, img in images.items():
        sel = frames[keys.INSTRUCTION] == i
        assert img.shape == (2, H, H, 3) and img.dtype == torch.uint8
        assert torch.equal(img, 255 - frames[keys.PIXELS][sel])
    # the transform form gives the same images
    via_transform = instruction_images(frames, CycleGANTranslate(Invert()))
    assert all(torch.equal(via_transform[i], images[i]) for i in images)
    path = save_instruction_figure(frames, Invert(), tmp_path / "fig4.png", episodes=[0, 1],
                                   stage_names=["initial", "pick", "place"])
    assert path.is_file() and path.stat().st_size > 1000
    bad = frames.clone()
    bad[keys.INSTRUCTION][bad[keys.INSTRUCTION] == 1] = -1
    with pytest.raises(ValueError, match="instruction 1"):
        instruction_images(bad, Invert())


def test_fidelity_report_csv(tmp_path) -> None:
    human, paired = paired_scenes(8, H, seed=2)
    lookup = {h.numpy().tobytes(): p for h, p in zip(human, paired, strict=True)}

    def perfect(px: torch.Tensor) -> torch.Tensor:
        return torch.stack([lookup[x.numpy().tobytes()] for x in px])

    def classifier(px: torch.Tensor) -> torch.Tensor:  # "stage" = is the dark gripper visible
        return ((px.float().mean(-1) < 80).flatten(1).sum(1) > 0).long()

    rows = fidelity_report(human, paired, {"identity": IdentityTranslator(), "oracle": perfect},
                           tmp_path / "fid.csv", classifier=classifier, batch_size=3)
    by = {r["translator"]: r for r in rows}
    assert by["oracle"]["l1"] == 0 and by["oracle"]["psnr_db"] == 100
    assert by["oracle"]["stage_agreement"] == 1.0
    assert by["identity"]["l1"] > 0.005 and by["identity"]["psnr_db"] < 40
    assert by["identity"]["stage_agreement"] == 0.0
    with open(tmp_path / "fid.csv") as fh:
        written = list(csv.DictReader(fh))
    assert [r["translator"] for r in written] == ["identity", "oracle"]
    assert float(written[0]["l1"]) == pytest.approx(by["identity"]["l1"], rel=1e-4)
    with pytest.raises(ValueError, match="differ"):
        fidelity_report(human, paired[:4], {"identity": IdentityTranslator()}, tmp_path / "x.csv")


def test_translator_group_configs(tmp_path) -> None:
    root = f"{config_dir()}/translator"
    identity = build_translator(OmegaConf.load(f"{root}/identity.yaml"))
    assert isinstance(identity, IdentityTranslator)
    cfg = OmegaConf.load(f"{root}/cyclegan.yaml")
    untrained = build_translator(cfg)
    assert isinstance(untrained, CycleGAN) and untrained.config["ngf"] == 32
    assert set(cfg.train) >= {"epochs", "batch_size", "lr", "lambda_cycle", "lambda_identity",
                              "pool_size", "decay_start", "augmentation"}
    human, robot = paired_scenes(4, H)
    # frame datasets work as inputs: a frame TensorDict and a dataset folder on disk
    robot_frames = TensorDict({keys.PIXELS: robot, keys.EPISODE: torch.zeros(4, dtype=torch.long)},
                              batch_size=[4])
    save_frames(tmp_path / "robot_random", robot_frames, {"kind": "robot_random"})
    trained = train_cyclegan(TensorDict({keys.PIXELS: human}, [4]), tmp_path / "robot_random",
                             _tiny_cfg(1), tmp_path, progress=False)
    cfg.checkpoint = str(tmp_path / "checkpoint.pt")
    loaded = build_translator(cfg)
    assert torch.equal(loaded(human), trained(human))
    oracle = build_translator(OmegaConf.load(f"{root}/oracle.yaml"))
    assert isinstance(oracle, OracleTranslator) and oracle.task == "coffee"


def test_oracle_translator_renders_paired_states_lazily(monkeypatch) -> None:
    """Contract with avid_rl.sim (faked here): one robot env, apply_robot_state per frame."""
    frames = _demo_frames()
    frames.set(PAIRED_STATE, TensorDict({"ee_pos": torch.rand(12, 3), "grip": torch.ones(12, 1)},
                                        batch_size=[12]))
    with pytest.raises(RuntimeError, match="simulator state"):
        OracleTranslator("coffee")(frames[keys.PIXELS])
    built, applied = [], []

    class FakeEnv:
        def __init__(self, task: str, image_size: int) -> None:
            self.size, self.ee = image_size, None
            self.physics = None
            self.task = types.SimpleNamespace(camera=types.SimpleNamespace(render=self.render))

        def reset(self) -> None:
            pass

        def render(self, physics: object) -> torch.Tensor:
            value = int(self.ee[0] * 100)
            return torch.full((self.size, self.size, 3), value, dtype=torch.uint8).numpy()

    def make_composer_env(task, embodiment, setting, image_size, **kw):
        built.append((task, embodiment, setting, image_size))
        return FakeEnv(task, image_size)

    def apply_robot_state(env, state):
        applied.append(sorted(state))
        env.ee = state["ee_pos"]
        return 0.0

    monkeypatch.setitem(sys.modules, "avid_rl.sim",
                        types.SimpleNamespace(make_composer_env=make_composer_env))
    monkeypatch.setitem(sys.modules, "avid_rl.sim.paired",
                        types.SimpleNamespace(apply_robot_state=apply_robot_state))
    images = instruction_images(frames, OracleTranslator("coffee", image_size=H))
    assert built == [("coffee", "robot", "default", H)]  # built once, lazily
    assert applied == [["ee_pos", "grip"]] * 6
    marked = frames[frames[keys.INSTRUCTION] == 2]
    expected = (marked[PAIRED_STATE]["ee_pos"][:, 0] * 100).long()
    assert images[2][:, 0, 0, 0].long().tolist() == expected.tolist()
    bound = OracleTranslator("coffee", image_size=H, state=frames[PAIRED_STATE])
    assert bound(frames[keys.PIXELS]).shape == (12, H, H, 3)
    with pytest.raises(KeyError, match="paired_state"):
        OracleTranslator("coffee").translate_frames(frames.exclude(PAIRED_STATE))


def one_demo(n: int, marks: dict[int, int]) -> TensorDict:
    """One demo of ``n`` 2x2 frames whose pixels are their time step, instruction ``i``
    marked at step ``marks[i]``."""
    instr = torch.full((n,), -1)
    for stage, t in marks.items():
        instr[t] = stage
    pixels = torch.arange(n, dtype=torch.uint8)[:, None, None, None].expand(n, 2, 2, 3)
    return TensorDict({keys.PIXELS: pixels.clone(), keys.INSTRUCTION: instr,
                       keys.EPISODE: torch.zeros(n, dtype=torch.int64),
                       keys.STEP: torch.arange(n)}, batch_size=[n])


def test_demo_negatives_are_frames_before_each_stage_boundary() -> None:
    from avid_rl.translation import IdentityTranslator, demo_negatives

    frames = one_demo(10, {0: 0, 1: 4, 2: 9})
    neg = demo_negatives(frames, IdentityTranslator(), margin=2)
    t = {s: v[:, 0, 0, 0].tolist() for s, v in neg.items()}
    assert t == {0: [4, 5, 6, 7, 8, 9], 1: [0, 1, 2], 2: [0, 1, 2, 3, 4, 5, 6, 7]}
    with pytest.raises(ValueError, match="margin"):
        demo_negatives(frames, IdentityTranslator(), margin=-1)


def test_approach_positives_are_the_frames_just_before_each_instruction_frame() -> None:
    from avid_rl.translation import IdentityTranslator, approach_positives

    n = 10  # two demos of 5 frames: instruction 0 at t=0, stage 1 at t=3 (and t=4)
    instr = torch.tensor([0, -1, -1, 1, -1, 0, -1, -1, -1, 1])
    pixels = torch.arange(n, dtype=torch.uint8)[:, None, None, None].expand(n, 2, 2, 3)
    frames = TensorDict({keys.PIXELS: pixels.clone(), keys.INSTRUCTION: instr,
                         keys.EPISODE: torch.tensor([0] * 5 + [1] * 5),
                         keys.STEP: torch.tensor([0, 1, 2, 3, 4] * 2)}, batch_size=[n])
    pos = approach_positives(frames, IdentityTranslator(), window=2)
    assert {s: v[:, 0, 0, 0].tolist() for s, v in pos.items()} == {1: [1, 2, 7, 8]}
    assert approach_positives(frames, IdentityTranslator(), window=0) == {}
    with pytest.raises(ValueError, match="window"):
        approach_positives(frames, IdentityTranslator(), window=-1)
    # their soft labels, same order: decay**k for the frame k steps before the instruction
    from avid_rl.translation import approach_targets

    soft = approach_targets(frames, window=2, decay=0.5)
    assert soft[1].tolist() == [0.25, 0.5, 0.25, 0.5] and list(soft) == [1]
    assert approach_targets(frames, window=2, decay=1.0)[1].eq(1).all()
    assert approach_targets(frames, window=0, decay=0.5) == {}
    with pytest.raises(ValueError, match="decay"):
        approach_targets(frames, window=2, decay=0.0)
    # approach_scale: the same slope, a step below the goal's label 1
    scaled = approach_targets(frames, window=2, decay=0.5, scale=0.5)
    assert scaled[1].tolist() == [0.125, 0.25, 0.125, 0.25]
    with pytest.raises(ValueError, match="scale"):
        approach_targets(frames, window=2, decay=0.5, scale=1.5)


def test_hold_positives_are_the_frames_after_each_mark_before_the_next_stage() -> None:
    from avid_rl.translation import IdentityTranslator, hold_positives

    frames = one_demo(10, {0: 0, 1: 4, 2: 6})
    pos = hold_positives(frames, IdentityTranslator(), window=3)
    # stage 1's frames stop before stage 2's mark; the last stage's run to the demo's end
    assert {s: v[:, 0, 0, 0].tolist() for s, v in pos.items()} == {1: [5], 2: [7, 8, 9]}
    assert hold_positives(frames, IdentityTranslator(), window=0) == {}
    with pytest.raises(ValueError, match="window"):
        hold_positives(frames, IdentityTranslator(), window=-1)


def test_oracle_translator_renders_from_the_robots_own_camera() -> None:
    """``translator=oracle`` gets the task's ``task.sim`` section and ``env.shadows``: with a
    camera probe set, its renders come from the camera the robot's observations come from
    (before, it rendered the lab's framing, so its instruction images showed another view)."""
    from hydra import compose, initialize_config_dir

    from avid_rl.envs import make_env
    from avid_rl.runs.phases import build_translator_from

    overrides = ["task=reach", "translator=oracle", "+task.sim.camera_fovy=20",
                 "+task.sim.camera_target=[-0.03,-0.05,0.11]", "+task.sim.cup_spread=0.3"]
    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=overrides)
    oracle = build_translator_from(cfg, {})
    assert oracle.env_kwargs["camera_fovy"] == 20 and oracle.env_kwargs["shadows"] is False
    robot = make_env(cfg, "robot")
    assert oracle._env().task.root_entity.framing == robot.composer_env.task.root_entity.framing


def test_delayed_instruction_marks_move_later_but_never_past_the_next_stage() -> None:
    from avid_rl.translation import IdentityTranslator, delay_instructions

    frames = one_demo(10, {0: 0, 1: 3, 2: 6})
    two_demos = torch.cat([frames, one_demo(10, {0: 0, 1: 3, 2: 6})])
    two_demos.set(keys.EPISODE, torch.arange(2).repeat_interleave(10))

    def marks(td: TensorDict) -> dict[int, list[int]]:
        instr = td.get(keys.INSTRUCTION)
        return {s: torch.nonzero(instr == s).flatten().tolist() for s in (0, 1, 2)}

    # every mark after stage 0 moves 2 steps, in each demo
    assert marks(delay_instructions(two_demos, 2)) == {0: [0, 10], 1: [5, 15], 2: [8, 18]}
    # a mark stops on the frame before the next stage's (the stages keep their order), the
    # last stage's on the demo's last frame
    assert marks(delay_instructions(frames, 5)) == {0: [0], 1: [5], 2: [9]}
    assert delay_instructions(frames, 0) is frames
    assert marks(frames) == {0: [0], 1: [3], 2: [6]}  # the input is left as it was
    images = instruction_images(delay_instructions(frames, 2), IdentityTranslator())
    assert images[1][:, 0, 0, 0].tolist() == [5]  # one_demo's pixels hold the frame index
    with pytest.raises(ValueError, match="delay"):
        delay_instructions(frames, -1)
    # one delay per stage (the user's t_i, picked per stage): stage 2 only
    assert marks(delay_instructions(two_demos, [0, 2])) == {0: [0, 10], 1: [3, 13],
                                                            2: [8, 18]}
    assert delay_instructions(frames, [0, 0]) is frames
    for bad, match in (([1], "one value per stage"), ([1, -1], ">= 0"), ([1, True], ">= 0"),
                       ("2", "whole number")):
        with pytest.raises(ValueError, match=match):
            delay_instructions(frames, bad)

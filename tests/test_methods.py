"""Contracts of the comparison methods (avid_rl.methods): config -> train -> results.

The methods run on a tiny two-stage point-reaching env (an ``EnvBase`` with the AvidEnv
keys: ``pixels``, ``stage``; 16×16 frames) and datasets recorded from it, so every
method trains and evaluates in seconds; the real-sim path is covered by tests/test_sweep.py.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from avid_rl import keys
from avid_rl.data.storage import FrameDataset, save_frames
from avid_rl.learning.evaluate import PROTOCOL_VERSION, TrialResult
from avid_rl.methods import build_runner, run_method, wilson_interval
from avid_rl.methods.common import (
    MethodRunner,
    Trained,
    eval_seeds,
    random_shift,
    rollout,
    to_net,
)
from avid_rl.methods.pixel_space import PixelStagePolicy
from avid_rl.methods.tcn import TCNReward, sample_triplets
from avid_rl.runs.results import ASSUMPTION_KEYS, DataBudget, build_results

CONF = str(Path(__file__).resolve().parent.parent / "conf")
# the comparison methods: every conf/method/*.yaml whose _target_ names a runner class
METHODS = sorted(p.stem for p in (Path(CONF) / "method").glob("*.yaml")
                 if "_target_" in OmegaConf.load(p))
SIZE = 16
TARGETS = ((0.3, 0.3), (0.7, 0.7))
RESULT_KEYS = {"protocol", "method", "task", "preset", "seed", "status", "error",
               "num_stages", "trials", "successes", "success_rate", "wilson_95", "images",
               "key_presses", "manual_interventions", "wall_time_s", "assumptions", "reached",
               "threads"}


class ToyStageEnv(EnvBase):
    """A point moved by (dx, dy); stage i once it has been within 0.12 of target i, in order."""

    batch_locked = True

    def __init__(self, embodiment: str = "robot", seed: int = 0) -> None:
        super().__init__(batch_size=torch.Size([]))
        self.num_stages = len(TARGETS)
        self.color = (40, 90, 230) if embodiment == "robot" else (230, 170, 130)
        self._rng = np.random.RandomState(seed)
        self.observation_spec = Composite({
            keys.PIXELS: Bounded(0, 255, (SIZE, SIZE, 3), dtype=torch.uint8),
            keys.STAGE: Bounded(0, self.num_stages, (1,), dtype=torch.int64)})
        self.action_spec = Bounded(-1.0, 1.0, (4,), dtype=torch.float32)
        self.reward_spec = Unbounded(shape=(1,))

    def _obs(self) -> TensorDict:
        img = np.full((SIZE, SIZE, 3), 60, np.uint8)
        for tx, ty in TARGETS:
            img[int(ty * (SIZE - 1)), int(tx * (SIZE - 1))] = (90, 90, 90)
        x, y = (self.pos * (SIZE - 2)).astype(int)
        img[y:y + 2, x:x + 2] = self.color
        while (self.stage < self.num_stages
               and np.linalg.norm(self.pos - TARGETS[self.stage]) < 0.12):
            self.stage += 1
        return TensorDict({keys.PIXELS: torch.from_numpy(img),
                           keys.STAGE: torch.tensor([self.stage])}, [])

    def _reset(self, td=None, **kwargs) -> TensorDict:
        self.pos, self.stage = self._rng.uniform(0.05, 0.2, size=2), 0
        out = self._obs()
        for k in (keys.DONE, keys.TERMINATED, keys.TRUNCATED):
            out.set(k, torch.zeros(1, dtype=torch.bool))
        return out

    def _step(self, td) -> TensorDict:
        a = td.get(keys.ACTION).numpy()
        self.pos = np.clip(self.pos + 0.08 * a[:2], 0.0, 1.0)
        out = self._obs()
        out.set(keys.REWARD, torch.zeros(1))
        for k in (keys.DONE, keys.TERMINATED, keys.TRUNCATED):
            out.set(k, torch.zeros(1, dtype=torch.bool))
        return out

    def _set_seed(self, seed) -> None:
        self._rng.seed(seed)

    def unrecoverable(self) -> bool:
        return False


class Scripted:
    """Heads to each target in turn (the toy's 'teleoperator')."""

    def __init__(self, env: ToyStageEnv, noise: float, rng: np.random.Generator) -> None:
        self.env, self.noise, self.rng = env, noise, rng

    def reset(self) -> None:
        pass

    def __call__(self, obs) -> torch.Tensor:
        goal = np.asarray(TARGETS[min(self.env.stage, len(TARGETS) - 1)])
        d = np.clip((goal - self.env.pos) / 0.08, -1, 1) + self.rng.normal(0, self.noise, 2)
        return torch.tensor([*np.clip(d, -1, 1), 0.0, 0.0], dtype=torch.float32)


class Random:
    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def reset(self) -> None:
        pass

    def __call__(self, obs) -> torch.Tensor:
        return torch.tensor(self.rng.uniform(-1, 1, 4), dtype=torch.float32)


def record(embodiment: str, policy_kind: str, episodes: int, steps: int, seed: int,
           actions: bool = True) -> FrameDataset:
    env = ToyStageEnv(embodiment)
    rng = np.random.default_rng(seed)
    chunks = []
    for e in range(episodes):
        policy = Scripted(env, 0.1, rng) if policy_kind == "scripted" else Random(rng)
        _, frames = rollout(env, policy, steps, seed + e, record=True)
        if not actions:
            frames.set(keys.ACTION, torch.zeros_like(frames.get(keys.ACTION)))
        stage = frames.get(keys.STAGE)
        instr = torch.full_like(stage, -1)
        instr[0] = 0
        for i in range(1, env.num_stages + 1):
            hit = torch.nonzero(stage >= i).flatten()
            if hit.numel():
                instr[hit[0]] = i
        frames.set(keys.INSTRUCTION, instr)
        frames.set(keys.EPISODE, torch.full_like(stage, e))
        chunks.append(frames)
    return FrameDataset(torch.cat(chunks))


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Tiny convs are fastest (and fairest to the shared 2-core machine) on one thread."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def datasets() -> dict[str, FrameDataset]:
    return {
        "human_demos": record("human", "scripted", 2, 16, 1, actions=False),
        "human_random": record("human", "random", 1, 8, 2, actions=False),
        "robot_random": record("robot", "random", 4, 8, 3),
        "robot_demos": record("robot", "scripted", 2, 16, 4),
    }


def smoke_cfg(method: str, *extra: str):
    with initialize_config_dir(CONF, version_base="1.3"):
        return compose("config", overrides=[f"method={method}", "preset=smoke", *extra])


def factory(seed: int) -> ToyStageEnv:
    return ToyStageEnv("robot", seed)


# ------------------------------------------------------------------------------ helpers
def test_wilson_interval_known_values() -> None:
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(11, 10)


def test_build_results_counts_cumulative_stages() -> None:
    recs = [TrialResult(i, i, stage, [s < stage for s in range(3)], [], 5, False, 0.0)
            for i, stage in enumerate([0, 1, 3, 2])]
    res = build_results(method="bc", task="coffee", preset="smoke", seed=0, num_stages=3,
                        trials=recs, budget=DataBudget(1, 2, 3),
                        assumptions=dict.fromkeys(ASSUMPTION_KEYS, False))
    assert set(res) == RESULT_KEYS
    assert res["successes"] == [3, 2, 1] and res["trials"] == 4
    assert res["success_rate"] == [0.75, 0.5, 0.25]
    assert res["images"] == {"demo": 1, "pretraining": 2, "online": 3}
    with pytest.raises(ValueError, match="assumptions lack"):
        build_results(method="x", task="t", preset="p", seed=0, num_stages=1, trials=[],
                      budget=DataBudget(), assumptions={"stage_aware": True})


def test_eval_seeds_are_new() -> None:
    assert eval_seeds(0, 3, base=10_000) == [10_000, 10_001, 10_002]
    seeds = eval_seeds(2, 5)
    collect = {2 * 1_000_003 + 100_000 * k + a for k in range(1, 5) for a in range(1000)}
    assert not collect & set(seeds)


def test_random_shift_keeps_shape_and_content_range() -> None:
    x = to_net(torch.randint(0, 256, (3, SIZE, SIZE, 3), dtype=torch.uint8))
    y = random_shift(x, 2, torch.Generator().manual_seed(0))
    assert y.shape == x.shape and y.min() >= x.min() and y.max() <= x.max()


# ------------------------------------------------------------------------------ methods
@pytest.mark.parametrize("method", METHODS)
def test_method_contract(method: str, datasets, tmp_path: Path) -> None:
    cfg = smoke_cfg(method)
    runner = build_runner(cfg.method)
    assert runner.name == method
    assert runner.assumptions == OmegaConf.to_container(cfg.method.assumptions)
    res = runner.run(cfg, datasets, tmp_path, env_factory=factory)
    on_disk = json.loads((tmp_path / "results.json").read_text())
    assert on_disk == json.loads(json.dumps(res))
    assert RESULT_KEYS <= set(on_disk)
    assert on_disk["status"] == "ok" and on_disk["method"] == method
    assert on_disk["trials"] == 2 and on_disk["num_stages"] == 2
    assert len(on_disk["successes"]) == 2 and len(on_disk["wilson_95"]) == 2
    assert on_disk["successes"][0] >= on_disk["successes"][1]
    rows = list(csv.DictReader((tmp_path / "trials.csv").open()))
    assert len(rows) == 2 and {"seed", "stages_passed", "stage1", "stage2", "steps"} <= set(rows[0])
    assert [int(r["seed"]) for r in rows] == [10_000, 10_001]  # algorithm.eval.seed + i
    imgs = on_disk["images"]
    n = {k: len(v) for k, v in datasets.items()}
    expected_demo = n["robot_demos"] if method in ("bc", "bco") else n["human_demos"]
    assert imgs["demo"] == expected_demo
    if method == "bc":
        assert imgs == {"demo": n["robot_demos"], "pretraining": 0, "online": 0}
    else:
        assert imgs["pretraining"] >= n["robot_random"]


def test_bco_alpha_counts_online_images(datasets, tmp_path: Path) -> None:
    cfg = smoke_cfg("bco", "method.online_iterations=1", "method.online_episodes=2",
                    "method.online_steps=5")
    res = build_runner(cfg.method).run(cfg, datasets, tmp_path, env_factory=factory)
    # two online episodes of <= 5 steps each: 2..12 frames
    assert 2 <= res["images"]["online"] <= 12
    assert len(res["extra"]["history"]) == 2


def test_full_video_uses_the_translator(datasets, tmp_path: Path) -> None:
    calls = []

    def invert(pixels: torch.Tensor) -> torch.Tensor:
        calls.append(pixels.shape[0])
        return 255 - pixels

    cfg = smoke_cfg("full_video")
    res = build_runner(cfg.method).run(cfg, datasets, tmp_path, translator=invert,
                                       env_factory=factory)
    assert sum(calls) == len(datasets["human_demos"])
    # the translator's other domain counts as pretraining data (Table I)
    assert res["images"]["pretraining"] == len(datasets["robot_random"]) + len(
        datasets["human_random"])


def test_bc_learns_the_toy_task(datasets, tmp_path: Path) -> None:
    """Enough BC steps on the scripted demos reach stage 1 in most trials."""
    cfg = smoke_cfg("bc", "method.train_steps=300", "method.batch_size=32",
                    "sizes.bc.eval_trials=4", "method.eval.max_steps=16")
    demos = {"robot_demos": record("robot", "scripted", 12, 16, 7)}
    res = build_runner(cfg.method).run(cfg, demos, tmp_path, env_factory=factory)
    assert res["successes"][0] >= 3, res


def test_failure_writes_failed_results(datasets, tmp_path: Path) -> None:
    cfg = smoke_cfg("bco")
    runner = build_runner(cfg.method)
    with pytest.raises(KeyError, match="robot_random"):
        runner.run(cfg, {"robot_demos": datasets["robot_demos"]}, tmp_path, env_factory=factory)
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["status"] == "failed" and "robot_random" in res["error"]
    assert res["trials"] == 0 and res["successes"] == [0, 0]  # the env has 2 stages


def test_bad_method_config_is_named() -> None:
    cfg = smoke_cfg("bc", "method.loss=huber")
    with pytest.raises(ValueError, match="huber"):
        build_runner(cfg.method)
    with pytest.raises(ValueError, match="runs method 'bc'"):
        build_runner({**OmegaConf.to_container(smoke_cfg("bc").method, resolve=True),
                      "name": "bco"})


def test_run_method_loads_collected_datasets(datasets, tmp_path: Path, monkeypatch) -> None:
    """run_method goes through the cached collect phase's summary and FrameDataset.load."""
    summary = {}
    for name, ds in datasets.items():
        path = save_frames(tmp_path / "data" / name, ds.frames, {"name": name})
        summary[name] = {"path": str(path), "frames": len(ds)}
    from avid_rl.methods import common
    from avid_rl.runs import phases

    monkeypatch.setattr(phases, "collect_phase", lambda cfg: (None, summary))
    monkeypatch.setattr(common, "default_env_factory", lambda cfg: factory)
    res = run_method(smoke_cfg("bc"), tmp_path / "run")
    assert res["status"] == "ok" and (tmp_path / "run" / "trials.csv").is_file()


def test_comparison_methods_read_the_instruction_frames_avid_reads(datasets, tmp_path: Path,
                                                                   monkeypatch) -> None:
    """``instructions.delay`` moves the marks of every method's human demos, not AVID's only."""
    from avid_rl.methods import load_datasets
    from avid_rl.runs import phases
    from avid_rl.translation import delay_instructions

    demos = datasets["human_demos"]
    path = save_frames(tmp_path / "data" / "human_demos", demos.frames, {"name": "human_demos"})
    summary = {"human_demos": {"path": str(path), "frames": len(demos)}}
    monkeypatch.setattr(phases, "collect_phase", lambda cfg: (None, summary))
    recorded = load_datasets(smoke_cfg("pixel_space"), ("human_demos",))[0]["human_demos"]
    delayed = load_datasets(smoke_cfg("pixel_space", "instructions.delay=2"),
                            ("human_demos",))[0]["human_demos"]
    expected = delay_instructions(demos.frames.to_tensordict(), 2).get(keys.INSTRUCTION)
    assert torch.equal(recorded.frames.get(keys.INSTRUCTION), demos.frames.get(keys.INSTRUCTION))
    assert torch.equal(delayed.frames.get(keys.INSTRUCTION), expected)
    assert not torch.equal(expected, demos.frames.get(keys.INSTRUCTION))


def test_resolve_translator_identity_and_trained_cyclegan(datasets, tmp_path: Path) -> None:
    from avid_rl.methods import resolve_translator

    assert resolve_translator(smoke_cfg("full_video", "translator=identity")) == (None,
                                                                                  "identity")
    cfg = smoke_cfg("full_video", "translator=cyclegan", f"translator.build.image_size={SIZE}",
                    "translator.build.ngf=4", "translator.build.ndf=4",
                    "translator.build.n_blocks=1", "translator.build.n_layers_d=1",
                    "translator.train.epochs=1",
                    "translator.train.decay_start=0", "translator.train.steps_per_epoch=1",
                    "translator.train.batch_size=2")
    translate, label = resolve_translator(cfg, datasets, tmp_path)
    assert "trained" in label and (tmp_path / "cyclegan").is_dir()
    px = datasets["human_demos"].frames.get(keys.PIXELS)[:3]
    out = translate(px)
    assert out.dtype == torch.uint8 and out.shape == px.shape


def test_tcn_shares_avids_world_model_and_planner(datasets, tmp_path: Path, monkeypatch) -> None:
    """Through run_method, TCN plans with the cached world model phase and cfg.planner."""
    from avid_rl.world_model.model import WorldModel
    from avid_rl.world_model.train import save_world_model

    summary = {n: {"path": str(save_frames(tmp_path / "data" / n, ds.frames, {}))}
               for n, ds in datasets.items()}
    wm_path = save_world_model(WorldModel(latent_dim=4, image_size=SIZE, channels=4,
                                          dynamics_hidden=[8]), tmp_path / "wm.pt")
    from avid_rl.methods import common
    from avid_rl.runs import phases

    calls = []
    monkeypatch.setattr(phases, "collect_phase", lambda cfg: (None, summary))
    monkeypatch.setattr(phases, "world_model_phase",
                        lambda cfg, data: calls.append(data) or {"model": str(wm_path)})
    monkeypatch.setattr(common, "default_env_factory", lambda cfg: factory)
    res = run_method(smoke_cfg("tcn"), tmp_path / "run")
    assert res["status"] == "ok", res.get("error")
    assert calls == [summary]
    assert res["extra"]["world_model"] == {"source": "pipeline world_model phase"}
    assert not (tmp_path / "run" / "world_model").exists()  # nothing trained here


# ------------------------------------------------------------------------------ pieces
class _FakeClassifiers:
    def __init__(self, probs):  # probs[stage] -> successive values returned
        self.probs = {k: list(v) for k, v in probs.items()}

    def prob(self, x, stage):
        return torch.tensor([self.probs[stage].pop(0)])


class _FakePlanner:
    def __init__(self, classifiers):
        self.classifiers, self.targets = classifiers, []

    def plan(self, pixels, stage):
        self.targets.append(stage)
        return torch.full((2, 4), float(stage))


def test_pixel_policy_runs_avids_stage_machine_forward_reset_and_give_up() -> None:
    from avid_rl.learning.evaluate import run_policy_trial
    from avid_rl.learning.stagewise import AlgorithmConfig
    from avid_rl.runs.components import SimRobot

    # stage 1 passes on the 2nd forward try; stage 2 never passes (K = 2 tries)
    clf = _FakeClassifiers({1: [0.1, 0.9], 2: [0.2, 0.3]})
    planner = _FakePlanner(clf)
    policy = PixelStagePolicy(planner, replan_every=2)
    cfg = AlgorithmConfig(K=2, attempt_steps=2, stop_on_threshold=False, progress=False)
    trial = run_policy_trial(SimRobot(ToyStageEnv()), policy, cfg, seed=0)
    # fwd 1, reset to 0, fwd 1 (pass), fwd 2, reset to 1, fwd 2 (fails twice): the trial ends
    assert planner.targets == [1, 0, 1, 2, 1, 2]
    assert trial.tries == [2, 2] and trial.steps == 12


class _Replay:
    """The same action sequence whatever the frame: two methods, identical episodes."""

    def __init__(self, actions: torch.Tensor) -> None:
        self.actions, self.t = actions, 0

    def reset(self) -> None:
        self.t = 0

    def __call__(self, obs) -> torch.Tensor:
        self.t += 1
        return self.actions[min(self.t - 1, len(self.actions) - 1)]


REPLAY = torch.tensor([[0.5, 0.5, 0.0, 0.0]] * 6 + [[1.0, 1.0, 0.0, 0.0]] * 12)


class _ReplayBC(MethodRunner):
    name = "bc"

    def train(self, cfg, datasets, out_dir, *, translator, env) -> Trained:
        return Trained(_Replay(REPLAY), DataBudget())


class _ReplayBCO(_ReplayBC):
    name = "bco"


def test_two_methods_on_the_same_episodes_are_scored_identically(tmp_path: Path) -> None:
    """One evaluator, one rule, one writer: the scores depend on the episode only."""
    cfg = OmegaConf.create({"seed": 0, "task": {"name": "toy", "num_stages": 2,
                                                "demo_steps": 18},
                            "preset": {"name": "smoke"},
                            "algorithm": {"eval": {"trials": 4, "seed": 500}}})
    flags = dict.fromkeys(ASSUMPTION_KEYS, False)
    out = {}
    for cls in (_ReplayBC, _ReplayBCO):
        runner = cls(assumptions=flags)
        out[cls.name] = runner.run(cfg, {}, tmp_path / cls.name,
                                   env_factory=lambda seed: ToyStageEnv(seed=seed))
    assert out["bc"]["protocol"] == out["bco"]["protocol"] == PROTOCOL_VERSION
    assert out["bc"]["successes"] == out["bco"]["successes"]
    assert sum(out["bc"]["successes"]) > 0  # the replay does reach stages: a real check
    rows = {name: list(csv.DictReader((tmp_path / name / "trials.csv").open()))
            for name in out}
    strip = [{k: v for k, v in r.items() if k != "wall_s"} for r in rows["bc"]]
    assert strip == [{k: v for k, v in r.items() if k != "wall_s"} for r in rows["bco"]]
    assert [int(r["seed"]) for r in rows["bc"]] == [500, 501, 502, 503]  # AVID's seeds


def test_tcn_triplets_respect_windows() -> None:
    videos = [(0, 20), (20, 50), (50, 53)]  # the last is too short for neg_gap=5
    a, p, n = sample_triplets(videos, 500, pos_window=2, neg_gap=5,
                              gen=torch.Generator().manual_seed(0))
    vid = lambda i: torch.bucketize(i, torch.tensor([20, 50]), right=True)  # noqa: E731
    assert torch.equal(vid(a), vid(p)) and torch.equal(vid(a), vid(n))
    assert ((a - p).abs() <= 2).all() and ((a - n).abs() >= 5).all()
    assert (a < 50).all()


def test_tcn_reward_prefers_the_time_aligned_target() -> None:
    class Decoder:
        def decode(self, z):  # latent -> a flat image whose brightness is z[0]
            return z[..., :1, None, None].expand(*z.shape[:-1], 3, SIZE, SIZE)

    class MeanEmbed(torch.nn.Module):
        def forward(self, x):
            return x.mean(dim=(1, 2, 3))[:, None]

    targets = torch.tensor([[-0.5], [0.0], [0.5]])  # brightness 0, 0.5, 1 at t = 0, 1, 2
    reward = TCNReward(MeanEmbed(), Decoder(), targets, horizon_len=2)
    z = torch.tensor([[0.5], [1.0]])[None, :, None, :].expand(1, 2, 2, 1)  # [B, N, L, D]
    r = reward(z)  # t=0: steps target t=1 (0.5 bright) then t=2 (1.0)
    assert r.shape == (1, 2, 2)
    assert r[0, 0, 0] > r[0, 1, 0] and r[0, 1, 1] > r[0, 0, 1]



def test_tcn_amortized_reward_ranks_like_the_decoded_one() -> None:
    """psi(z) stands in for phi(decode(z)) (amortize_steps > 0): on latents it was not fitted
    on, the reward it gives orders candidates as the decoded reward does."""
    from avid_rl.methods.tcn import fit_amortized

    class Decoder:  # latent -> a flat image whose three channels are sigmoid(z[:3])
        def decode(self, z):
            return torch.sigmoid(z[..., :3])[..., None, None].expand(*z.shape[:-1], 3, 8, 8)

    class ChannelEmbed(torch.nn.Module):  # phi: unit-norm channel means
        def forward(self, x):
            return torch.nn.functional.normalize(x.mean(dim=(2, 3)), dim=-1)

    g = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    psi, cosine = fit_amortized(ChannelEmbed(), Decoder(), torch.randn(3000, 8, generator=g),
                                steps=1500)
    assert cosine > 0.95
    targets = torch.nn.functional.normalize(torch.randn(3, 3, generator=g), dim=-1)
    exact = TCNReward(ChannelEmbed(), Decoder(), targets, horizon_len=2)
    fast = TCNReward(ChannelEmbed(), Decoder(), targets, horizon_len=2, amortized=psi)
    z = torch.randn(1, 64, 2, 8, generator=g)  # [B, N, L, D] planner candidates
    r_exact, r_fast = exact(z).sum(-1).flatten(), fast(z).sum(-1).flatten()
    assert r_fast.shape == r_exact.shape == (64,)
    rank = lambda v: v.argsort().argsort().float()  # noqa: E731
    assert torch.corrcoef(torch.stack([rank(r_exact), rank(r_fast)]))[0, 1] > 0.9


def test_pixel_cem_is_the_one_cem_and_climbs_the_pixel_reward() -> None:
    """The pixel-space ablation plans with LatentCEM over flattened frames: with dynamics
    that brighten the frame by action[0] and a classifier that likes bright frames, the
    plan pushes action[0] up."""
    from avid_rl.methods.pixel_space import PixelCEM
    from avid_rl.planners import LatentCEM

    class Brighten(torch.nn.Module):
        def forward(self, x, a):
            return x + 0.1 * a[:, :1, None, None]

    class LikesBright:
        def log_prob(self, x, stage):
            return torch.nn.functional.logsigmoid(x.mean(dim=(1, 2, 3)) * 10 - 2)

    cem = PixelCEM(Brighten(), LikesBright(), horizon=3, num_candidates=32, num_elites=4,
                   iterations=3, seed=0, image_size=8)
    assert isinstance(cem.cem, LatentCEM)
    plan = cem.plan(torch.zeros(8, 8, 3, dtype=torch.uint8), stage=1)
    assert plan.shape == (3, 4) and plan.abs().max() <= 1
    assert (plan[:, 0] > 0.5).all()


def test_reached_counts_a_stage_passed_through_but_not_held() -> None:
    """results.json / eval.json ``reached``: a trial that got into stage 1 but had left it
    when the policy moved on counts there and not in ``successes`` (the one rule)."""
    from avid_rl.learning.evaluate import EvalResult, TrialResult

    def trial(i: int, passed: int, first: list[int]) -> TrialResult:
        return TrialResult(trial=i, seed=i, stages_passed=passed,
                           stage_ok=[s < passed for s in range(2)], tries=[1], steps=9,
                           unrecoverable=False, wall_s=0.0, first_step=first)

    trials = [trial(0, 0, [3, -1]), trial(1, 1, [2, -1]), trial(2, 0, [-1, -1])]
    res = build_results(method="avid", task="toy", preset="smoke", seed=0, num_stages=2,
                        trials=trials, budget=DataBudget(),
                        assumptions=dict.fromkeys(ASSUMPTION_KEYS, True))
    assert res["successes"] == [1, 0] and res["reached"] == [2, 0]
    ev = EvalResult(num_stages=2, trials=trials, successes=[1, 0], rates=[1 / 3, 0.0],
                    intervals=[(0.0, 1.0)] * 2, wall_s=0.0)
    assert ev.reached == [2, 0] and ev.to_json()["reached"] == [2, 0]

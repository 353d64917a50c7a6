"""What every comparison method shares: results schema, evaluation, small conv nets.

A method is a :class:`MethodRunner` built from ``conf/method/<name>.yaml`` with
``hydra.utils.instantiate``. ``run(cfg, datasets, out_dir)`` trains from the collected
frame datasets, evaluates ``N`` trials in :class:`~avid_rl.envs.AvidEnv` on AVID's
evaluation seeds with AVID's evaluator and success rule
(:func:`avid_rl.learning.evaluate.evaluate_policy`), and writes ``results.json`` +
``trials.csv`` through :mod:`avid_rl.runs.results`, the one results writer.
The data budget is logged the way Table I of the paper counts it: demonstration,
pretraining and online images.
"""

from __future__ import annotations

import logging
import os
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict, TensorDictBase
from torch import nn

from avid_rl import keys
from avid_rl.data.storage import FrameDataset, check_writable, episode_bounds
from avid_rl.fitting import fit_minibatches
from avid_rl.learning.evaluate import TrialResult, evaluate_policy
from avid_rl.learning.stagewise import AlgorithmConfig, algorithm_config
from avid_rl.loggers import make_logger
from avid_rl.planners.base import reseed_if_able, trial_seed
from avid_rl.runs.results import (
    DataBudget,
    build_results,
    check_assumptions,
    write_results,
)

log = logging.getLogger("avid_rl.methods")

# Evaluation seeds live far from the collection seeds (collect uses seed * 1_000_003 +
# 100_000 * k for k = 1..4), so evaluation always sees new initial states.
# Seed ranges, named in one place. Evaluation uses algorithm.eval.seed + i (AVID's 10_000 +
# i, so every method sees the same initial states; EVAL_SEED_OFFSET without it); the
# methods' own online rollouts draw from blocks of their own, so no training rollout ever
# replays an evaluation scene.
EVAL_SEED_OFFSET = 900_000
ONLINE_SEED_OFFSET = {"bco": 50_000, "full_video": 50_000, "tcn": 60_000}
SEEDS_PER_ITERATION = 1000  # online iteration it uses offset + it * SEEDS_PER_ITERATION


def online_seeds(method: str, seed: int, episodes: int, iteration: int) -> list[int]:
    """Seeds of ``method``'s online rollouts in ``iteration`` (disjoint from evaluation)."""
    base = ONLINE_SEED_OFFSET.get(method, ONLINE_SEED_OFFSET["bco"])
    return [s + base + SEEDS_PER_ITERATION * iteration for s in eval_seeds(seed, episodes)]
DEFAULT_TRIALS = 10

Translator = Callable[[torch.Tensor], torch.Tensor]  # uint8 [B,H,W,3] -> uint8 [B,H,W,3]
EnvFactory = Callable[[int], Any]  # seed -> AvidEnv-like env (reset/step/num_stages/set_seed)


class Policy(Protocol):
    """A closed-loop controller: ``reset()`` per episode, ``__call__(obs) -> action [4]``."""

    def reset(self) -> None: ...

    def __call__(self, obs: TensorDictBase) -> torch.Tensor: ...


# --------------------------------------------------------------------------- rollouts
def eval_seeds(seed: int, trials: int, base: int | None = None) -> list[int]:
    """Evaluation seeds ``base + i``: ``algorithm.eval.seed`` (AVID's, so every method
    sees the same initial states) or, without it, a block disjoint from collection seeds."""
    if base is None:
        base = int(seed) * 1_000_003 + EVAL_SEED_OFFSET
    return [int(base) + i for i in range(int(trials))]


def rollout(env: Any, policy: Policy, max_steps: int, seed: int, record: bool = False
            ) -> tuple[TrialResult, TensorDict | None]:
    """Run ``policy`` for up to ``max_steps`` in ``env`` from ``seed`` (online data
    collection; evaluation goes through :func:`evaluate`, the one evaluator).

    Stops once every stage is reached (the stage is cumulative, later steps change
    nothing) or when the policy sets ``finished``. With ``record`` the frames come back
    in the storage layout (pixels, action, stage, step; episode 0), for online data.
    """
    start = time.perf_counter()
    num_stages = int(env.num_stages)
    env.set_seed(int(seed))
    td = env.reset()
    policy.reset()
    first = [-1] * num_stages
    pixels, actions, stages = [td.get(keys.PIXELS)], [], [int(td.get(keys.STAGE))]
    steps = 0
    for t in range(int(max_steps)):
        if getattr(policy, "finished", False) or stages[-1] >= num_stages:
            break
        with torch.no_grad():
            action = policy(td).detach().float().reshape(4).clamp(-1, 1)
        td.set(keys.ACTION, action)
        td = env.step(td).get("next")
        steps = t + 1
        stage = int(td.get(keys.STAGE))
        for i in range(stages[-1], stage):
            first[i] = steps
        stages.append(stage)
        if record:
            pixels.append(td.get(keys.PIXELS))
            actions.append(action)
    unrec = bool(env.unrecoverable()) if hasattr(env, "unrecoverable") else False
    reached = max(stages)
    rec = TrialResult(trial=0, seed=int(seed), stages_passed=reached,
                      stage_ok=[i < reached for i in range(num_stages)], tries=[],
                      steps=steps, unrecoverable=unrec, wall_s=time.perf_counter() - start,
                      first_step=first)
    frames = None
    if record:
        n = len(pixels)
        action = torch.zeros(n, 4)
        if actions:
            action[: n - 1] = torch.stack(actions)
        stage_t = torch.tensor(stages[:n], dtype=torch.int64)
        frames = TensorDict({
            keys.PIXELS: torch.stack(pixels), keys.ACTION: action,
            keys.EPISODE: torch.zeros(n, dtype=torch.int64), keys.STEP: torch.arange(n),
            keys.STAGE: stage_t, keys.INSTRUCTION: torch.full((n,), -1, dtype=torch.int64),
        }, batch_size=[n])
    return rec, frames


class ReactiveStagePolicy:
    """A method's ``Policy`` (frame -> action, no stages) as the evaluator's StagePolicy."""

    stage_aware = False

    def __init__(self, policy: Policy) -> None:
        self.policy = policy

    def reset(self) -> None:
        self.policy.reset()

    def reseed(self, seed: int) -> None:
        reseed_if_able(self.policy, seed)

    def prob(self, pixels: torch.Tensor, state: dict[str, Any], stage: int) -> float:
        return 0.0

    def act(self, pixels: torch.Tensor, state: dict[str, Any], stage: int) -> torch.Tensor:
        with torch.no_grad():
            return self.policy(TensorDict({keys.PIXELS: pixels}, batch_size=[])).detach()


def protocol_config(cfg: Any, trials: int, seed_base: int) -> AlgorithmConfig:
    """AVID's evaluation settings (α, K, attempt/reset steps, max tries) from
    ``cfg.algorithm`` (defaults without one), with this run's trials and seeds."""
    node = cfg_select(cfg, "algorithm", None)
    kwargs: dict[str, Any] = {}
    if node is not None:
        kwargs = dict(OmegaConf.to_container(node, resolve=True) if isinstance(
            node, DictConfig) else node)
        kwargs.pop("_target_", None)
    algo = algorithm_config(**kwargs)
    algo.eval.trials, algo.eval.seed, algo.eval.videos = int(trials), int(seed_base), 0
    algo.progress = False
    return algo


def evaluate(policy: Any, env: Any, cfg: Any, out_dir: Path, *, trials: int, seed_base: int,
             max_steps: int, desc: str = "evaluate") -> list[TrialResult]:
    """``trials`` feedback-free trials by the one evaluator on seeds ``seed_base + i``.

    ``policy`` is a method's frame -> action ``Policy`` or a stage-aware ``StagePolicy``
    (the pixel-space ablation's); ``env`` an AvidEnv-like TorchRL env.
    """
    from avid_rl.runs.components import SimRobot

    stage_policy = policy if hasattr(policy, "prob") else ReactiveStagePolicy(policy)
    result = evaluate_policy(SimRobot(env), stage_policy, protocol_config(cfg, trials,
                                                                          seed_base),
                             Path(out_dir) / "eval", desc=desc, max_steps=max_steps,
                             task=str(cfg_select(cfg, "task.name", "task")))
    return result.trials


def collect_online(policy: Policy, env: Any, seeds: Sequence[int], max_steps: int
                   ) -> TensorDict:
    """Roll ``policy`` from each seed, recording every frame (online data); episodes 0..n-1."""
    chunks = []
    for i, seed in enumerate(seeds):
        _, frames = rollout(env, policy, max_steps, seed, record=True)
        frames.set(keys.EPISODE, torch.full_like(frames.get(keys.EPISODE), i))
        chunks.append(frames)
    return torch.cat(chunks)


# --------------------------------------------------------------------------- data helpers
def transition_index(dataset: FrameDataset) -> torch.Tensor:
    """Indices ``t`` whose frame ``t + 1`` is in the same episode (valid (o, a, o') rows)."""
    ep = dataset.frames.get(keys.EPISODE)
    if ep.numel() < 2:
        return torch.zeros(0, dtype=torch.long)
    same = ep[1:] == ep[:-1]
    return torch.nonzero(same).flatten()


def episodes_of(dataset: FrameDataset) -> list[tuple[int, int]]:
    """(start, stop) of each episode of a dataset."""
    return episode_bounds(dataset.frames.get(keys.EPISODE))


def pixels_of(dataset: FrameDataset) -> torch.Tensor:
    """All pixels of a dataset as one in-memory uint8 tensor [N, H, W, 3]."""
    return torch.as_tensor(dataset.frames.get(keys.PIXELS)).clone()


def translate_frames(frames: TensorDictBase, translator: Translator | None) -> torch.Tensor:
    """Translated uint8 pixels [N, H, W, 3] of flat ``frames`` (``None``: the raw pixels).

    Goes through :func:`avid_rl.translation.apply_translator`, so a pixel translator, a
    ``CycleGANTranslate`` transform and the oracle (which reads the frames' state) all work.
    """
    pixels = torch.as_tensor(frames.get(keys.PIXELS))
    if translator is None:
        return pixels.clone()
    from avid_rl.translation.translators import apply_translator

    out = apply_translator(translator, frames)
    if out.dtype != torch.uint8 or tuple(out.shape) != tuple(pixels.shape):
        raise ValueError(f"translator must map uint8 {tuple(pixels.shape)} to the same shape "
                         f"and dtype, got {out.dtype} {tuple(out.shape)}")
    return out.cpu()


def require_dataset(datasets: Mapping[str, FrameDataset], name: str, method: str
                    ) -> FrameDataset:
    """``datasets[name]``, or a clear error naming what is missing."""
    if name not in datasets:
        raise KeyError(f"method {method!r} needs dataset {name!r}; got {sorted(datasets)}")
    ds = datasets[name]
    if len(ds) == 0:
        raise ValueError(f"method {method!r}: dataset {name!r} is empty")
    return ds


# --------------------------------------------------------------------------- networks
def to_net(pixels: torch.Tensor) -> torch.Tensor:
    """uint8 ``[..., H, W, 3]`` -> float ``[N, 3, H, W]`` in [-0.5, 0.5]."""
    if pixels.dtype != torch.uint8:
        raise TypeError(f"pixels must be uint8 [..., H, W, 3], got {pixels.dtype}")
    x = pixels.reshape(-1, *pixels.shape[-3:])
    return x.permute(0, 3, 1, 2).float().div(255.0).sub(0.5)


def random_shift(x: torch.Tensor, pad: int, generator: torch.Generator | None = None
                 ) -> torch.Tensor:
    """DrQ-style augmentation: pad by ``pad`` (replicate) and crop back at a random offset."""
    if pad <= 0:
        return x
    n, _, h, w = x.shape
    padded = nn.functional.pad(x, (pad, pad, pad, pad), mode="replicate")
    ox = torch.randint(0, 2 * pad + 1, (n,), generator=generator)
    oy = torch.randint(0, 2 * pad + 1, (n,), generator=generator)
    rows = (oy[:, None] + torch.arange(h)[None]).clamp(max=h + 2 * pad - 1)
    cols = (ox[:, None] + torch.arange(w)[None]).clamp(max=w + 2 * pad - 1)
    idx_n = torch.arange(n)[:, None, None]
    return padded.permute(0, 2, 3, 1)[idx_n, rows[:, :, None], cols[:, None, :]].permute(0, 3, 1, 2)


class ConvTrunk(nn.Module):
    """Stride-2 conv stack from ``image_size`` down to 4×4, then a linear layer to ``out_dim``."""

    def __init__(self, in_channels: int = 3, out_dim: int = 64, channels: int = 16,
                 image_size: int = 64) -> None:
        super().__init__()
        if image_size < 8 or image_size & (image_size - 1):
            raise ValueError(f"image_size must be a power of two >= 8, got {image_size}")
        n_down = image_size.bit_length() - 3
        layers: list[nn.Module] = []
        c = in_channels
        for i in range(n_down):
            c_out = channels * min(2 ** i, 4)
            layers += [nn.Conv2d(c, c_out, 4, 2, 1), nn.ReLU()]
            c = c_out
        self.convs = nn.Sequential(*layers)
        self.head = nn.Linear(c * 16, out_dim)
        self.out_dim = out_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.convs(x).flatten(1))


class ConvPolicyNet(nn.Module):
    """Pixels -> action mean in [-1, 1] (tanh) and a state-independent log-std."""

    def __init__(self, action_dim: int = 4, channels: int = 16, hidden: int = 64,
                 image_size: int = 64, in_frames: int = 1) -> None:
        super().__init__()
        self.trunk = ConvTrunk(3 * in_frames, hidden, channels, image_size)
        self.mlp = nn.Sequential(nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                                 nn.Linear(hidden, action_dim))
        self.log_std = nn.Parameter(torch.zeros(action_dim))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return torch.tanh(self.mlp(self.trunk(x))), self.log_std.clamp(-5, 2).expand(x.shape[0], -1)


def regression_loss(mean: torch.Tensor, log_std: torch.Tensor, target: torch.Tensor,
                    kind: str) -> torch.Tensor:
    """``mse`` or Gaussian ``nll`` (learned diagonal std) of ``target`` under the policy."""
    if kind == "mse":
        return nn.functional.mse_loss(mean, target)
    if kind == "nll":
        return (0.5 * ((target - mean) / log_std.exp()) ** 2 + log_std).sum(-1).mean()
    raise ValueError(f"loss must be 'mse' or 'nll', got {kind!r}")


def fit_policy(net: ConvPolicyNet, obs: torch.Tensor, actions: torch.Tensor, *, steps: int,
               batch_size: int, lr: float, loss: str, seed: int, augment_pad: int = 0,
               desc: str = "bc", logger: object | None = None) -> list[float]:
    """Behavioural cloning of ``actions [N, 4]`` from uint8 ``obs [N, H, W, 3]``."""
    if obs.shape[0] != actions.shape[0] or obs.shape[0] == 0:
        raise ValueError(f"need as many (>0) observations as actions, got {obs.shape[0]} and "
                         f"{actions.shape[0]}")

    def batch_loss(gen: torch.Generator) -> torch.Tensor:
        idx = torch.randint(0, obs.shape[0], (min(batch_size, obs.shape[0]),), generator=gen)
        mean, log_std = net(random_shift(to_net(obs[idx]), augment_pad, gen))
        return regression_loss(mean, log_std, actions[idx].float(), loss)

    return fit_minibatches(net, batch_loss, steps=steps, lr=lr, seed=seed, name=desc,
                           logger=logger)


class NetPolicy:
    """Closed-loop policy from a :class:`ConvPolicyNet`: the mean action (deterministic)."""

    def __init__(self, net: ConvPolicyNet, noise_std: float = 0.0, seed: int = 0) -> None:
        self.net, self.noise_std, self.seed = net, float(noise_std), int(seed)
        self.gen = torch.Generator().manual_seed(self.seed)

    def reset(self) -> None:
        """No per-episode state."""

    def reseed(self, seed: int) -> None:
        self.gen.manual_seed(trial_seed(self.seed, seed))

    @torch.no_grad()
    def __call__(self, obs: TensorDictBase) -> torch.Tensor:
        mean, _ = self.net(to_net(obs.get(keys.PIXELS)))
        action = mean[0]
        if self.noise_std > 0:
            action = action + self.noise_std * torch.randn(action.shape, generator=self.gen)
        return action.clamp(-1, 1)


# --------------------------------------------------------------------------- the runner
@dataclass
class Trained:
    """What a method's ``train`` hands to evaluation."""

    policy: Policy
    budget: DataBudget
    extra: dict[str, Any] = field(default_factory=dict)
    key_presses: dict[str, int] = field(default_factory=dict)
    manual_interventions: int = 0


def cfg_select(cfg: Any, key: str, default: Any = None) -> Any:
    """``OmegaConf.select`` that also accepts plain dicts (tests) and missing sections."""
    if isinstance(cfg, DictConfig):
        value = OmegaConf.select(cfg, key, default=default)
        return OmegaConf.to_container(value, resolve=True) if isinstance(value, DictConfig) \
            else value
    node: Any = cfg
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return default
        node = node[part]
    return node


def default_env_factory(cfg: Any) -> EnvFactory:
    """Robot ``AvidEnv`` of the run's task and env settings (``avid_rl.envs.make_env``)."""
    from avid_rl.envs.avid_env import make_env

    def factory(seed: int) -> Any:
        return make_env(cfg, embodiment="robot", seed=seed)

    return factory


class MethodRunner:
    """Base of the comparison methods: train, evaluate, write results.

    Subclasses set ``name`` and implement :meth:`train`; ``needs`` names the collected
    datasets :func:`avid_rl.methods.run_method` loads for them (``None``: every one) and
    ``translated`` whether it gives them the run's translator for the human frames.
    Hyperparameters come from the method's yaml; ``eval`` = ``{trials, max_steps}``
    (``null``: ``algorithm.eval.trials`` if the config has it, else 10;
    ``algorithm.eval.max_steps`` or ``task.demo_steps``). Sizes per preset come in through
    the yaml's interpolations of ``sizes.<method>`` (set by the presets).
    """

    name = "method"
    needs: tuple[str, ...] | None = None  # datasets run_method loads (the Table I sources)
    translated = False  # run_method resolves the run's translator for it
    translator_label: str | None = None  # where the translator came from (run_method sets it)

    def __init__(self, name: str | None = None, assumptions: Mapping[str, Any] | None = None,
                 eval: Mapping[str, Any] | None = None, seed_offset: int = 0) -> None:
        if name is not None and name != self.name:
            raise ValueError(f"{type(self).__name__} runs method {self.name!r}, config says "
                             f"{name!r}")
        self.assumptions = check_assumptions(assumptions or {}, self.name)
        self.eval_cfg = dict(eval or {})
        self.seed_offset = int(seed_offset)
        self.logger: Any = None  # the run's TorchRL logger (cfg.logger), set by run()

    # -- subclass API
    def train(self, cfg: Any, datasets: Mapping[str, FrameDataset], out_dir: Path, *,
              translator: Translator | None, env: Any) -> Trained:  # pragma: no cover
        raise NotImplementedError

    # -- shared
    def trials(self, cfg: Any) -> int:
        n = self.eval_cfg.get("trials")
        if n is None:
            n = cfg_select(cfg, "algorithm.eval.trials", DEFAULT_TRIALS)
        if int(n) < 1:
            raise ValueError(f"evaluation trials must be >= 1, got {n}")
        return int(n)

    def max_steps(self, cfg: Any) -> int:
        n = self.eval_cfg.get("max_steps")
        if n is None:
            n = cfg_select(cfg, "algorithm.eval.max_steps", None)
        if n is None:
            n = cfg_select(cfg, "task.demo_steps", None)
        if n is None or int(n) < 1:
            raise ValueError(f"method {self.name!r}: no evaluation horizon (set "
                             f"method.eval.max_steps or task.demo_steps), got {n}")
        return int(n)

    def run(self, cfg: Any, datasets: Mapping[str, FrameDataset], out_dir: str | os.PathLike,
            *, translator: Translator | None = None, env_factory: EnvFactory | None = None
            ) -> dict[str, Any]:
        """Train, evaluate and write ``results.json`` + ``trials.csv``; returns the results.

        A failure still writes ``results.json`` (``status: failed`` with the error), so a
        sweep's tables show the run as failed instead of dropping it; then it re-raises.
        """
        out = check_writable(out_dir)
        start = time.perf_counter()
        seed = int(cfg_select(cfg, "seed", 0))
        torch.manual_seed(seed + self.seed_offset)
        np.random.seed((seed + self.seed_offset) % 2**32)
        common = dict(method=self.name, task=str(cfg_select(cfg, "task.name", "?")),
                      preset=str(cfg_select(cfg, "preset.name", "?")), seed=seed,
                      assumptions=self.assumptions)
        num_stages = int(cfg_select(cfg, "task.num_stages", 0) or 0)
        try:
            self.logger = make_logger(cfg_select(cfg, "logger", None), self.name, out)
            factory = env_factory or default_env_factory(cfg)
            env = factory(seed)
            num_stages = int(env.num_stages)
            trained = self.train(cfg, datasets, out, translator=translator, env=env)
            base = eval_seeds(seed, 1, cfg_select(cfg, "algorithm.eval.seed", None))[0]
            records = evaluate(trained.policy, env, cfg, out, trials=self.trials(cfg),
                               seed_base=base, max_steps=self.max_steps(cfg),
                               desc=f"evaluate {self.name}")
            results = build_results(
                **common, num_stages=num_stages, trials=records, budget=trained.budget,
                wall_time_s=time.perf_counter() - start, key_presses=trained.key_presses,
                manual_interventions=trained.manual_interventions,
                extra={**trained.extra, "translator": self.translator_label}
                if self.translator_label else trained.extra)
            write_results(out, results, records)
            log.info("%s: %s", self.name, results["success_rate"])
            return results
        except Exception as err:
            results = build_results(
                **common, num_stages=num_stages, trials=[], budget=DataBudget(),
                status="failed", error=f"{type(err).__name__}: {err}",
                wall_time_s=time.perf_counter() - start,
                extra={"traceback": traceback.format_exc(limit=20)})
            write_results(out, results, [])
            raise


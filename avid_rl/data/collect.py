"""Recording the four datasets AVID needs, as frame datasets on disk.

- ``human_demos``: scripted human demonstrations (the demo videos), with instruction frames;
- ``human_random``: the human moving around without doing the task (CycleGAN data);
- ``robot_random``: random robot actions, cycling through the task's settings (the paper's
  human interventions between random segments);
- ``robot_demos``: scripted robot demonstrations *with actions* (the BC/BCO comparisons).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from tqdm.auto import tqdm

from avid_rl import keys
from avid_rl.data.preview import save_previews
from avid_rl.data.storage import check_writable, save_frames
from avid_rl.envs.avid_env import AvidEnv, make_env

DATASETS = ("human_demos", "human_random", "robot_random", "robot_demos")

Policy = Callable[[AvidEnv], np.ndarray]


class SmoothRandomPolicy:
    """Temporally correlated random actions (an AR(1) process clipped to [-1, 1]).

    Uniform i.i.d. actions make the end effector jitter in place; correlated ones wander
    over the workspace, which is what random pretraining data needs to cover.

    ``grip_switch`` (None: the grip command is the AR(1) process too) makes the grip a
    binary command that starts where the fingers are (shut on a cup handed to the gripper)
    and changes sign with this probability each step. The AR(1) grip changes sign every few
    steps, so a cup handed to the gripper is dropped within a median 2 steps and the world
    model never sees one carried across the table (docs/diagnose.md).
    """

    def __init__(self, rng: np.random.Generator, correlation: float = 0.8, scale: float = 1.0,
                 grip_switch: float | None = None, grip_dim: int = 3):
        if not 0.0 <= correlation < 1.0:
            raise ValueError(f"correlation must be in [0, 1), got {correlation}")
        self.grip_switch = check_grip_switch(grip_switch)
        self.rng, self.correlation, self.scale = rng, correlation, scale
        self.grip_dim = int(grip_dim)
        self._action = np.zeros(4)

    def reset(self, env: AvidEnv) -> None:
        self._action = self.rng.uniform(-1, 1, size=4)
        if self.grip_switch is not None:
            closure = float(env.composer_env.task.embodiment.grip(env.physics))
            self._action[self.grip_dim] = 1.0 if closure > SHUT_CLOSURE else -1.0

    def __call__(self, env: AvidEnv) -> np.ndarray:
        noise = self.rng.normal(0.0, self.scale, size=4)
        c = self.correlation
        grip = self._action[self.grip_dim]
        self._action = c * self._action + np.sqrt(1 - c * c) * noise
        if self.grip_switch is not None:
            self._action[self.grip_dim] = -grip if self.rng.random() < self.grip_switch \
                else grip
        return np.clip(self._action, -1.0, 1.0).astype(np.float32)


SHUT_CLOSURE = 0.2  # grip closure above which the fingers count as shut (0.43 on the cup)


def check_grip_switch(value: Any) -> float | None:
    """``data.robot_random.grip_switch``: None, or a probability in (0, 1]."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not 0.0 < float(value) <= 1.0:
        raise ValueError(f"data.robot_random.grip_switch must be null or a probability in "
                         f"(0, 1], got {value!r}")
    return float(value)


class ScriptedPolicy:
    """Adapter from :class:`avid_rl.sim.scripted.ScriptedController` to a collection policy."""

    def __init__(self, task: str, embodiment: str, seed: int, noise: float):
        from avid_rl.sim.scripted import ScriptedController

        self.controller = ScriptedController(
            task, embodiment, np.random.RandomState(seed), noise=noise
        )

    def reset(self, env: AvidEnv) -> None:
        self.controller.reset(env.composer_env)

    def __call__(self, env: AvidEnv) -> np.ndarray:
        return np.asarray(self.controller.act(env.last_timestep), dtype=np.float32)


def record_episode(
    env: AvidEnv,
    policy: Any,
    num_steps: int,
    seed: int,
    stop_on_success: bool = False,
    record_actions: bool = True,
) -> TensorDict:
    """Roll ``policy`` for ``num_steps`` actions and return its ``num_steps + 1`` frames.

    Frame ``t`` holds the observation at ``t`` and the action taken there. The frame at
    which ``stage`` first reaches ``i`` is marked ``instruction = i`` (frame 0 is 0), which
    for scripted demos is the paper's user-picked instruction time step.
    """
    flags = (keys.REWARD, keys.DONE, keys.TERMINATED, keys.TRUNCATED)

    def observation(td: TensorDict) -> TensorDict:
        out = td.exclude(*flags)
        if env.embodiment == "human":  # what the oracle translator needs to re-render it
            from avid_rl.sim.paired import paired_state

            paired = {k: torch.from_numpy(v) for k, v in paired_state(env.composer_env).items()}
            out.set(keys.PAIRED_STATE, TensorDict(paired, []))
        return out

    env.set_seed(seed)
    td = env.reset()
    policy.reset(env)
    obs, actions = [observation(td)], []
    for _ in range(num_steps):
        action = torch.from_numpy(policy(env))
        td.set(keys.ACTION, action)
        td = env.step(td).get("next")
        actions.append(action)
        obs.append(observation(td))
        if stop_on_success and int(td.get(keys.STAGE)) >= env.num_stages:
            break
    frames = torch.stack(obs).to_tensordict()
    n = frames.shape[0]
    action = torch.zeros(n, 4)
    if record_actions and actions:
        action[: n - 1] = torch.stack(actions)
    stage = frames.get(keys.STAGE).reshape(n)
    instruction = torch.full((n,), -1, dtype=torch.int64)
    instruction[0] = 0
    for i in range(1, env.num_stages + 1):
        hit = torch.nonzero(stage >= i).flatten()
        if hit.numel():
            instruction[hit[0]] = i
    frames.set(keys.STAGE, stage)
    frames.set(keys.ACTION, action)
    frames.set(keys.STEP, torch.arange(n))
    frames.set(keys.INSTRUCTION, instruction)
    return frames


@dataclass
class CollectionResult:
    """A collected dataset's path and its headline numbers."""

    path: Path
    frames: int
    episodes: int
    images_per_s: float
    success_rate: float | None = None


def segment_of(episode: int, num_episodes: int, num_segments: int) -> int:
    """Which of ``num_segments`` equal segments (one per setting change) episode
    ``episode`` of ``num_episodes`` falls in; the last segment takes any remainder."""
    per_segment = max(1, -(-num_episodes // num_segments))  # ceil
    return min(episode // per_segment, num_segments - 1)


def _collect(
    name: str,
    envs: Sequence[AvidEnv],
    make_policy: Callable[[int], Any],
    num_episodes: int,
    num_steps: int,
    seed: int,
    out_dir: Path,
    meta: dict[str, Any],
    demos: bool = False,
) -> CollectionResult:
    """Record ``num_episodes`` episodes (env ``e % len(envs)``-th segment) and save them."""
    episodes, attempts, frames_total = [], 0, 0
    start = time.perf_counter()
    seeds = []
    bar = tqdm(total=num_episodes, desc=f"collect {name}", unit="ep", leave=False)
    while len(episodes) < num_episodes:
        if attempts >= 3 * num_episodes + 10:
            raise RuntimeError(
                f"{name}: only {len(episodes)} of {num_episodes} scripted demos succeeded in "
                f"{attempts} attempts; the task or controller is broken"
            )
        env = envs[segment_of(len(episodes), num_episodes, len(envs))]
        episode_seed = seed + attempts
        attempts += 1
        ep = record_episode(
            env,
            make_policy(episode_seed),
            num_steps,
            episode_seed,
            stop_on_success=demos,
            record_actions=name != "human_demos",
        )
        if demos and int(ep.get(keys.STAGE)[-1]) < env.num_stages:
            continue  # a failed demo is discarded, as a person would
        ep.set(keys.EPISODE, torch.full((ep.shape[0],), len(episodes), dtype=torch.int64))
        episodes.append(ep)
        seeds.append(episode_seed)
        frames_total += ep.shape[0]
        bar.update(1)
        bar.set_postfix(images=frames_total)
    bar.close()
    elapsed = time.perf_counter() - start
    frames = torch.cat(episodes)
    success = len(episodes) / attempts if demos else None
    meta = {
        **meta,
        "dataset": name,
        "episodes": len(episodes),
        "frames": frames.shape[0],
        "episode_seeds": seeds,
        "settings": [env.setting for env in envs],
        "attempts": attempts,
        "success_rate": success,
        "images_per_s": frames.shape[0] / elapsed,
        "wall_time_s": elapsed,
    }
    path = save_frames(out_dir / name, frames, meta)
    save_previews(frames, path, title=name)
    return CollectionResult(
        path, frames.shape[0], len(episodes), frames.shape[0] / elapsed, success
    )


def random_data_settings(cfg: DictConfig) -> list[str]:
    """The settings ``robot_random`` cycles: ``data.robot_random.settings``, or every
    setting of the task but the opt-in ones; ``ValueError`` names any the task lacks."""
    from avid_rl.sim import settings_for

    valid = settings_for(cfg.task.name)
    named = list(OmegaConf.select(cfg, "data.robot_random.settings", default=None) or [])
    bad = [s for s in named if s not in valid]
    if bad:
        raise ValueError(f"unknown setting(s) {bad} for task {cfg.task.name!r} in "
                         f"data.robot_random.settings; valid: {valid}")
    return named or settings_for(cfg.task.name, opt_in=False)


def collect_all(
    cfg: DictConfig, out_dir: str | Path, which: Sequence[str] = DATASETS
) -> dict[str, CollectionResult]:
    """Collect the datasets named in ``which`` with the budgets in ``cfg.data``.

    Every dataset is validated (names, budgets, output folder) before any is recorded, so
    bad input fails before anything is half-written.
    """
    out_dir = check_writable(out_dir)
    unknown = sorted(set(which) - set(DATASETS))
    if unknown:
        raise ValueError(f"unknown dataset(s) {unknown}; choose from {list(DATASETS)}")
    data = cfg.data
    settings = random_data_settings(cfg)
    for name in which:
        for field in ("episodes", "steps"):
            if int(data[name][field]) <= 0:
                raise ValueError(f"data.{name}.{field} must be positive, got {data[name][field]}")
    meta = {"config": OmegaConf.to_container(cfg, resolve=True), "seed": int(cfg.seed)}
    base = int(cfg.seed) * 1_000_003
    results = {}
    noise = float(data.scripted_noise)
    for offset, name in enumerate(which):
        d = data[name]
        embodiment = name.split("_")[0]
        demos = name.endswith("_demos")
        if name == "robot_random":
            # the person changes the setting n times: n + 1 segments, cycling the settings
            segments = [settings[i % len(settings)] for i in range(int(d.setting_changes) + 1)]
            built = {s: make_env(cfg, "robot", setting=s) for s in dict.fromkeys(segments)}
            envs = [built[s] for s in segments]
        else:
            envs = [make_env(cfg, embodiment)]
        if demos:
            def make_policy(s: int, e: str = embodiment) -> Any:
                return ScriptedPolicy(cfg.task.name, e, s, noise)
        else:
            def make_policy(s: int, switch: float | None = d.get("grip_switch")) -> Any:
                return SmoothRandomPolicy(np.random.default_rng(s), grip_switch=switch)
        results[name] = _collect(name, envs, make_policy, int(d.episodes), int(d.steps),
                                 base + 100_000 * (offset + 1), out_dir, meta, demos=demos)
    return results

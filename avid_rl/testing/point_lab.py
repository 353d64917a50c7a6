"""The point lab: AVID's whole loop, with its real parts, where perception is easy.

:class:`~avid_rl.testing.toy.PointWorld` rendered as 32×32 pixels (the point's position is
the frame's colour), two stages (reach x = 0.3, then x = 0.6, each ~7 steps). It runs the
real pipeline pieces on it: the ELBO :class:`~avid_rl.world_model.WorldModel` trained on
random robot data, :class:`~avid_rl.world_model.StageClassifiers` trained on "instruction
images" (frames at the stage ends) against all random frames, the latent CEM, Algorithm 1
(:class:`~avid_rl.learning.stagewise.StageWiseTrainer`) with the sim oracle, and AVID's
evaluator. The same run with ``planner="random"`` is the floor. On the simulated lab the
chain breaks at the classifier's slope (docs/diagnose.md); here, where the latent is the
position, it must not. ``tests/test_learning.py`` asserts that it does not.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from avid_rl import keys
from avid_rl.data.storage import FrameDataset
from avid_rl.files import CHECKPOINT
from avid_rl.learning.evaluate import evaluate, wilson_interval
from avid_rl.learning.oracles import SimOracle
from avid_rl.learning.stagewise import StageWiseTrainer, algorithm_config
from avid_rl.planners import LatentCEM, RandomPlanner
from avid_rl.runs.components import LatentModel, LatentPlanner
from avid_rl.testing.toy import PointWorld
from avid_rl.world_model import StageClassifiers, WorldModel
from avid_rl.world_model.train import train_world_model

IMAGE_SIZE = 32
STAGE_ENDS = (0.05, 0.3, 0.6)  # the start (stage 0) and the two stage goals


def point_lab_world(render: str = "colour", dot: int = 4) -> PointWorld:
    """Two stages 0.3 apart from the start, 4 cm radius, 4 cm a step, a little noise;
    ``render="dot"`` shows the position as a ``dot``-px dot instead of the frame's colour."""
    return PointWorld(centers=STAGE_ENDS[1:], radius=0.04, start=STAGE_ENDS[0], gain=0.04,
                      image_size=IMAGE_SIZE, noise=0.005, render=render, dot=dot)


def point_lab_dataset(episodes: int = 40, steps: int = 20, seed: int = 0,
                      render: str = "colour", dot: int = 4) -> FrameDataset:
    """Random-action episodes from random positions: the robot's random data."""
    world, rng = point_lab_world(render, dot), np.random.default_rng(seed)
    frames = []
    for ep in range(episodes):
        world.reset(seed=ep)
        px, st = world.set_position(float(rng.uniform(0.0, 1.0)))
        rows: dict[str, list[torch.Tensor]] = {"px": [], "a": [], "x": [], "p": []}
        for _ in range(steps):
            a = torch.tensor(rng.uniform(-1.0, 1.0, world.action_dim), dtype=torch.float32)
            for k, v in (("px", px), ("a", a), ("x", st["position"]), ("p", st["predicates"])):
                rows[k].append(v)
            px, st = world.step(a)
        frames.append(TensorDict({
            keys.PIXELS: torch.stack(rows["px"]), keys.ACTION: torch.stack(rows["a"]),
            keys.EPISODE: torch.full((steps,), ep), keys.STEP: torch.arange(steps),
            keys.STAGE: torch.zeros(steps, dtype=torch.int64),
            keys.INSTRUCTION: torch.full((steps,), -1),
            keys.STATE: TensorDict({"position": torch.stack(rows["x"]),
                                    "predicates": torch.stack(rows["p"])}, [steps]),
        }, [steps]))
    return FrameDataset(torch.cat(frames), meta={"kind": "point_lab", "seed": seed})


@dataclass
class PointLabResult:
    """Per-stage cumulative successes of the evaluation, and Algorithm 1's key presses."""

    successes: list[int]
    trials: int
    key_presses: tuple[int, int]  # (yes, no)

    def interval(self, stage: int) -> tuple[float, float]:
        """95 % Wilson interval of stage ``stage``'s success rate (1-based)."""
        return wilson_interval(self.successes[stage - 1], self.trials)


def run_point_lab(out_dir: str | Path, planner: str = "cem", seed: int = 0, trials: int = 20,
                  head: str = "mlp", render: str = "colour",
                  world_model_steps: int = 400, dot: int = 4,
                  foreground_weight: float = 0.0,
                  world_model_from: str | Path | None = None) -> PointLabResult:
    """Train the world model and C_0..C_2, run Algorithm 1, evaluate ``trials`` trials on
    seeds 1000+ (about 10 s on 2 cores); ``planner="random"`` swaps only the planner.

    ``world_model_from``: the folder of an earlier run with the same data and world-model
    settings. Its finished checkpoint is resumed, with its RNG state, instead of training
    the same model again, so the two runs differ only after the model."""
    if planner not in ("cem", "random"):
        raise ValueError(f"planner must be 'cem' or 'random', got {planner!r}")
    out = Path(out_dir)
    if world_model_from is not None:
        ckpt = Path(world_model_from) / "world_model" / CHECKPOINT
        if not ckpt.is_file():
            raise ValueError(f"world_model_from: no world-model checkpoint at {str(ckpt)!r}")
        step = int(torch.load(ckpt, map_location="cpu", weights_only=True)["step"])
        if step != world_model_steps:
            raise ValueError(f"world_model_from: {str(ckpt)!r} holds a model trained "
                             f"{step} steps, not world_model_steps={world_model_steps}")
        (out / "world_model").mkdir(parents=True, exist_ok=True)
        shutil.copy2(ckpt, out / "world_model" / CHECKPOINT)
    torch.manual_seed(seed)
    data = point_lab_dataset(seed=seed, render=render, dot=dot)
    world_model = WorldModel(latent_dim=4, action_dim=4, image_size=IMAGE_SIZE, channels=8,
                             dynamics_hidden=[64, 64])
    train_cfg = {"steps": world_model_steps, "batch_size": 16, "seq_len": 8, "pictures": False,
                 "seed": seed, "resume": world_model_from is not None, "log_every": 50,
                 "checkpoint_every": 1000, "foreground_weight": foreground_weight}
    train_world_model(world_model, data, train_cfg, out / "world_model")
    model = LatentModel(world_model, train_cfg, out / "train")
    classifiers = StageClassifiers(num_stages=2, latent_dim=4, head=head, hidden=[16],
                                   steps=300, seed=seed)
    world = point_lab_world(render, dot)
    for stage, x in enumerate(STAGE_ENDS):  # "instruction images": frames at the stage ends
        classifiers.add_positives(stage, torch.stack(
            [world.set_position(x + d)[0] for d in np.linspace(-0.01, 0.01, 5)]))
    classifiers.fit(encode=model.encode, negatives_pool=data.frames.get(keys.PIXELS))
    algo = algorithm_config(
        alpha=0.8, K=3, attempt_steps=15, explore_steps=4, explore_queries=2, reverse=False,
        seed=seed, progress=False,
        retrain={"model_steps": 0, "classifier_steps": 150, "every": 1, "pool_size": 400},
        budget={"images": 400, "passes": 3}, eval={"trials": trials, "seed": 1000, "videos": 0})
    if planner == "cem":
        search = LatentCEM(world_model, lambda z: torch.zeros(z.shape[:-1]), horizon=6,
                           num_candidates=100, num_elites=10, iterations=3, seed=seed)
    else:
        search = RandomPlanner(seed=seed)
    plan = LatentPlanner(search)
    with StageWiseTrainer(point_lab_world(render, dot), model, classifiers, plan, SimOracle(), algo,
                          out / "train", initial_data=data.frames.to_tensordict()) as trainer:
        training = trainer.run()
    result = evaluate(point_lab_world(render, dot), model, classifiers, plan, algo, out / "eval",
                      training=training, task="point_lab")
    return PointLabResult(list(result.successes), trials,
                          (int(training.get("queries_success", 0)),
                           int(training.get("queries_failure", 0))))

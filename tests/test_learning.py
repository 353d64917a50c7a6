"""An honest learning test: AVID's whole loop (the real world model, stage classifiers,
latent CEM and Algorithm 1 with a ground-truth oracle) gets a stage done measurably more
often than the random planner, on a small pixel lab and a fixed set of seeds.

The lab: a square on a 32x32 image, moved by ``action[:2]``. Stage 1: its centre in the
right third; stage 2: also in the bottom third (in order). The instruction images are
renders of the goal regions (the stand-in for translated demo frames).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from avid_rl.learning.evaluate import LatentStagePolicy, evaluate_policy
from avid_rl.learning.oracles import SimOracle
from avid_rl.learning.stagewise import AlgorithmConfig, StageWiseTrainer
from avid_rl.planners import LatentCEM, RandomPlanner
from avid_rl.runs.components import LatentModel, LatentPlanner
from avid_rl.world_model import StageClassifiers, WorldModel, moving_square_dataset
from avid_rl.world_model.synthetic import render_squares
from avid_rl.world_model.train import train_world_model

SIZE, SIDE, STEP_PX = 32, 5, 4.0
HI = SIZE - SIDE


def _predicates(xy: torch.Tensor) -> torch.Tensor:
    cx, cy = xy[0] + SIDE / 2, xy[1] + SIDE / 2
    right = bool(cx > 2 * SIZE / 3)
    return torch.tensor([right, right and bool(cy > 2 * SIZE / 3)])


class SquareLab:
    """The stage machine's Env over the moving square (the dynamics of the training data)."""

    num_stages, action_dim = 2, 4

    def __init__(self) -> None:
        self.xy = torch.zeros(2)
        self.rng = np.random.default_rng(0)

    def _obs(self) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        pixels = render_squares(self.xy[None], torch.tensor([False]), SIZE, SIDE)[0]
        return pixels, {"predicates": _predicates(self.xy), "unrecoverable": torch.tensor(False)}

    def reset(self, seed: int | None = None):
        self.rng = np.random.default_rng(seed)
        self.xy = torch.tensor(self.rng.uniform(0, SIZE / 3, 2), dtype=torch.float32)
        return self._obs()

    def step(self, action: torch.Tensor):
        self.xy = (self.xy + STEP_PX * torch.as_tensor(action)[:2].float()).clamp(0, HI)
        return self._obs()

    def snapshot(self) -> dict:
        return {"xy": self.xy.clone()}

    def restore(self, snapshot: dict) -> None:
        self.xy = snapshot["xy"].clone()


def _instruction_images(g: torch.Generator) -> dict[int, torch.Tensor]:
    """Renders of each stage's region (stage 0: the start region), 8 per stage."""
    lo = {0: (0, 0), 1: (2 * SIZE / 3 - SIDE / 2 + 1, SIZE / 3), 2: (2 * SIZE / 3 - SIDE / 2 + 1,
                                                                   2 * SIZE / 3 - SIDE / 2 + 1)}
    out = {}
    for s, (x0, y0) in lo.items():
        span = torch.tensor([SIZE / 3 - 2.0, SIZE / 3 - 2.0])
        xy = (torch.tensor([x0, y0]) + torch.rand(8, 2, generator=g) * span).clamp(0, HI)
        out[s] = render_squares(xy, torch.zeros(8, dtype=torch.bool), SIZE, SIDE)
    return out


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> dict:
    torch.set_num_threads(1)
    tmp = tmp_path_factory.mktemp("learning")
    torch.manual_seed(0)
    data = moving_square_dataset(num_episodes=40, length=16, image_size=SIZE, side=SIDE,
                                 step_px=STEP_PX, seed=0)
    wm = WorldModel(latent_dim=8, image_size=SIZE, channels=8, dynamics_hidden=[64, 64])
    train_cfg = dict(steps=300, batch_size=16, seq_len=6, log_every=50, checkpoint_every=1000,
                     image_every=1000, prediction_k=4, pictures=False, resume=False, seed=0)
    train_world_model(wm, data, train_cfg, tmp / "wm")
    model = LatentModel(wm, train_cfg, tmp / "online")
    classifiers = StageClassifiers(num_stages=2, latent_dim=8, hidden=[32], steps=300, seed=0)
    for stage, images in _instruction_images(torch.Generator().manual_seed(1)).items():
        classifiers.add_positives(stage, images)
    classifiers.fit(encode=model.encode, negatives_pool=data.frames["pixels"])
    planner = LatentPlanner(LatentCEM(wm, lambda z: z.sum(-1), horizon=4, num_candidates=64,
                                      num_elites=8, iterations=2, seed=0))
    cfg = AlgorithmConfig(alpha=0.8, K=2, attempt_steps=8, explore_steps=2, explore_queries=1,
                          reverse=False, progress=False, seed=0,
                          retrain={"model_steps": 20, "classifier_steps": 100, "every": 1,
                                   "pool_size": 400},
                          budget={"images": 200, "passes": 4},
                          eval={"trials": 12, "seed": 5000, "videos": 0, "max_tries": 2})
    with StageWiseTrainer(SquareLab(), model, classifiers, planner, SimOracle(), cfg,
                          tmp / "train", initial_data=data.frames.to_tensordict()) as trainer:
        summary = trainer.run()
    return {"tmp": tmp, "model": model, "classifiers": classifiers, "planner": planner,
            "wm": wm, "cfg": cfg, "summary": summary}


def test_avid_beats_the_random_planner(trained: dict) -> None:
    cfg, tmp = trained["cfg"], trained["tmp"]
    avid = LatentStagePolicy(trained["model"], trained["classifiers"], trained["planner"], 4)
    ours = evaluate_policy(SquareLab(), avid, cfg, tmp / "eval_avid")
    random = LatentStagePolicy(trained["model"], trained["classifiers"],
                               LatentPlanner(RandomPlanner(seed=0)), 4)
    baseline = evaluate_policy(SquareLab(), random, cfg, tmp / "eval_random")
    assert trained["summary"]["queries"] > 0  # Algorithm 1 really asked the oracle
    # same seeds, same stage machine and classifiers: only the planner differs
    assert ours.successes[0] >= baseline.successes[0] + 4, (ours.successes, baseline.successes)

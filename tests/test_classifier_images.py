"""Stage classifiers keep images, not latents: a refit after a world-model update uses the
current encoder, also after a checkpoint is loaded in a fresh process (issue 9)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from avid_rl.testing import moving_square_dataset
from avid_rl.world_model import StageClassifiers, WorldModel
from avid_rl.world_model.train import save_world_model, train_world_model

ALPHA = 0.8
SMALL = dict(latent_dim=8, image_size=32, channels=8, dynamics_hidden=[32, 32])
TRAIN = dict(steps=150, batch_size=8, seq_len=6, log_every=50, checkpoint_every=1000,
             image_every=1000, prediction_k=4, num_pictures=2, pictures=False, resume=False)
CLF = dict(num_stages=1, latent_dim=8, hidden=[32], steps=500, seed=0)


@pytest.fixture(scope="module")
def setting(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """A world model, classifiers fitted on its encoder, then the model fine-tuned."""
    torch.set_num_threads(1)
    tmp = tmp_path_factory.mktemp("clf_images")
    ds = moving_square_dataset(num_episodes=16, length=12, image_size=32, seed=0)
    px, ep = ds.frames["pixels"], ds.frames["episode"]
    centre_x = ds.frames["state", "xy"][:, 0] + 2.5
    right, left = centre_x > 22, centre_x < 10  # square clearly in one third or the other
    torch.manual_seed(0)
    model = WorldModel(**SMALL)
    train_world_model(model, ds, TRAIN, tmp / "wm0")

    def encode(x: torch.Tensor) -> torch.Tensor:
        return model.encode(x)[0]

    instruction = px[right & (ep < 12)][:10]
    background = px[left & (ep < 12)]
    classifiers = StageClassifiers(**CLF)
    classifiers.add_positives(1, instruction)
    classifiers.set_background(background)
    classifiers.fit(encode=encode)
    torch.save(classifiers.state_dict(), tmp / "classifiers.pt")
    with torch.no_grad():
        before = encode(instruction)
        # the old way: latents of the encoder of the day, kept as the training set
        stale = StageClassifiers(**CLF)
        stale.add_positives(1, before)
        stale.set_background(encode(background))
    train_world_model(model, ds, {**TRAIN, "steps": 150, "lr": 3e-3, "seed": 5}, tmp / "wm1")
    save_world_model(model, tmp / "model.pt")
    return {"tmp": tmp, "model": model, "encode": encode, "classifiers": classifiers,
            "stale": stale, "instruction": instruction, "before": before,
            "held_background": px[left & (ep >= 12)]}


def _moved(before: torch.Tensor, after: torch.Tensor) -> float:
    spread = (before - before.mean(0)).norm(dim=-1).mean()
    return float((after - before).norm(dim=-1).mean() / spread)


def test_refit_encodes_images_with_the_current_encoder(setting: dict) -> None:
    encode, instruction = setting["encode"], setting["instruction"]
    with torch.no_grad():
        after = encode(instruction)
    assert _moved(setting["before"], after) > 1.0  # the fine-tune really moved the latents

    fresh, stale = setting["classifiers"], setting["stale"]
    fresh.fit(encode=encode)
    stale.fit(encode=None)  # its stored "images" are old latents
    with torch.no_grad():
        held = encode(setting["held_background"])
        assert fresh.prob(after, 1).min() > ALPHA
        assert (fresh.prob(held, 1) < 1 - ALPHA).float().mean() >= 0.9
        stale_ok = bool(stale.prob(after, 1).min() > ALPHA) and \
            bool((stale.prob(held, 1) < 1 - ALPHA).float().mean() >= 0.9)
    assert not stale_ok, "a classifier trained on stale latents should not transfer"


def test_checkpoint_keeps_images_and_a_fresh_process_refits(setting: dict) -> None:
    tmp = setting["tmp"]
    state = torch.load(tmp / "classifiers.pt", weights_only=True)
    assert state["_extra_state"]["positives_1"].dtype == torch.uint8  # images, not latents
    script = f"""
import torch
from avid_rl.testing import moving_square_dataset
from avid_rl.world_model import StageClassifiers
from avid_rl.world_model.train import load_world_model
torch.set_num_threads(1)
model = load_world_model({str(tmp / 'model.pt')!r})
c = StageClassifiers(**{CLF!r})
c.load_state_dict(torch.load({str(tmp / 'classifiers.pt')!r}, weights_only=True))
enc = lambda x: model.encode(x)[0]
c.fit(encode=enc)
with torch.no_grad():
    print(float(c.prob(enc(c.positives[1]), 1).min()))
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parent.parent, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert float(out.stdout.strip().splitlines()[-1]) > ALPHA


def test_bad_images_are_refused() -> None:
    c = StageClassifiers(**CLF)
    c.add_positives(1, torch.zeros(2, 32, 32, 3, dtype=torch.uint8))
    with pytest.raises(ValueError, match="item shape"):
        c.add_negatives(1, torch.zeros(2, 16, 16, 3, dtype=torch.uint8))
    with pytest.raises(ValueError, match="stage"):
        c.add_positives(5, torch.zeros(1, 32, 32, 3, dtype=torch.uint8))
    with pytest.raises(ValueError, match="latents"):
        c.fit(encode=lambda x: torch.zeros(x.shape[0], 3))


def test_image_shift_fits_on_shifted_copies_and_keeps_the_stored_images() -> None:
    """classifier.build.image_shift: fit encodes positive_copies shifted copies of each
    positive and one of every other image, each a crop of the edge-padded original; the
    stored images (the checkpoint's) stay as they were."""
    from avid_rl.images import random_shift

    g = torch.Generator().manual_seed(0)
    pos = torch.randint(0, 256, (3, 12, 12, 3), generator=g, dtype=torch.uint8)
    background = torch.randint(0, 256, (20, 12, 12, 3), generator=g, dtype=torch.uint8)
    seen: list[torch.Tensor] = []

    def encode(x: torch.Tensor) -> torch.Tensor:
        seen.append(x.clone())
        return x.float().mean((1, 2))  # [N, 3]

    c = StageClassifiers(num_stages=1, latent_dim=3, hidden=[8], steps=5, seed=0,
                         image_shift=2, positive_copies=4)
    c.add_positives(1, pos)
    c.set_background(background)
    c.fit(encode, stages=[1])
    assert torch.equal(c.positives[1], pos) and torch.equal(c.background, background)
    shifted_pos = next(x for x in seen if len(x) == 12)  # 3 positives x 4 copies
    assert shifted_pos.dtype == torch.uint8 and any(len(x) == 20 for x in seen)
    padded = torch.nn.functional.pad(pos.permute(0, 3, 1, 2).float(), (2,) * 4,
                                     mode="replicate")
    for i, image in enumerate(shifted_pos.permute(0, 3, 1, 2).float()):
        crops = [padded[i % 3, :, y:y + 12, x:x + 12] for y in range(5) for x in range(5)]
        assert any(torch.equal(image, crop) for crop in crops), i
    assert not all(torch.equal(shifted_pos[i], pos[i % 3]) for i in range(12))
    assert random_shift(pos, 0, g) is pos

"""World-model contracts: ELBO, training/resume/checkpoints, evaluation, transforms, classifiers."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.utils import check_env_specs
from torchrl.objectives import LossModule

from avid_rl import keys
from avid_rl.data.storage import FrameDataset, save_frames
from avid_rl.testing import moving_square_dataset
from avid_rl.world_model import (
    ClassifierReward,
    LatentEncode,
    StageClassifiers,
    WorldModel,
    WorldModelLoss,
    accuracy,
    evaluate_command,
    evaluate_world_model,
    gaussian_kl,
    load_world_model,
    precision_recall,
    train_world_model,
)
from avid_rl.world_model.loss import median_frame, proprio_readings
from avid_rl.world_model.model import pixels_to_float
from avid_rl.world_model.train import sample_sequences

CONF = Path(__file__).resolve().parent.parent / "conf"
SMALL = dict(latent_dim=8, image_size=32, channels=8, dynamics_hidden=[32, 32])
TRAIN = dict(steps=40, batch_size=8, seq_len=6, log_every=5, checkpoint_every=20,
             image_every=1000, prediction_k=4, num_pictures=2, pictures=False)


pytestmark = pytest.mark.usefixtures("one_thread")



@pytest.fixture(scope="module")
def squares():
    return moving_square_dataset(num_episodes=6, length=12, image_size=32, seed=0)


@pytest.mark.parametrize("encoder", [{"encoder": "conv"}, {"encoder": "spatial_softmax"},
                                     {"encoder": "conv", "coord_channels": True}])
def test_api_shapes_and_bad_input(encoder: dict) -> None:
    m = WorldModel(**SMALL, **encoder)
    px = torch.randint(0, 255, (2, 3, 32, 32, 3), dtype=torch.uint8)
    mean, std = m.encode(px)
    assert mean.shape == std.shape == (2, 3, 8) and (std > 0).all()
    assert m.decode(mean).shape == (2, 3, 3, 32, 32)
    mu, sig = m.dynamics(mean, torch.zeros(2, 3, 4))
    assert mu.shape == sig.shape == (2, 3, 8) and (sig > 0).all()
    assert torch.allclose(m.transition(mean, torch.zeros(2, 3, 4)), mu)
    with pytest.raises(ValueError, match="pixels"):
        m.encode(torch.zeros(2, 64, 64, 3, dtype=torch.uint8))
    with pytest.raises(TypeError, match="uint8"):
        m.encode(torch.zeros(2, 32, 32, 3))
    with pytest.raises(ValueError, match="image_size"):
        WorldModel(image_size=48)
    with pytest.raises(ValueError, match="unknown encoder 'vit'"):
        WorldModel(encoder="vit")


def test_spatial_softmax_encoder_round_trips_through_a_checkpoint(squares, tmp_path: Path
                                                                   ) -> None:
    m = WorldModel(**SMALL, encoder="spatial_softmax", keypoints=4)
    train_world_model(m, squares, {**TRAIN, "steps": 3}, tmp_path)
    back = load_world_model(tmp_path / "world_model.pt").eval()
    assert back.config["encoder"] == "spatial_softmax" and back.config["keypoints"] == 4
    px = squares.frames["pixels"][:4]
    assert torch.equal(back.encode(px)[0], m.eval().encode(px)[0])


def test_gaussian_kl_matches_torch_distributions() -> None:
    from torch.distributions import Independent, Normal, kl_divergence

    a, b, c, d = torch.randn(5, 3), torch.rand(5, 3) + 0.1, torch.randn(5, 3), torch.rand(5, 3) + .1
    ref = kl_divergence(Independent(Normal(a, b), 1), Independent(Normal(c, d), 1))
    assert torch.allclose(gaussian_kl(a, b, c, d), ref, atol=1e-5)


def test_loss_module_keys_and_options(squares) -> None:
    m = WorldModel(**SMALL)
    loss = WorldModelLoss(m, free_nats=1.0, kl_balance=0.8)
    assert isinstance(loss, LossModule)
    seqs = sample_sequences(squares.sequence_buffer(5, 20), 4, 5)
    out = loss(seqs)
    assert {"loss_reconstruction", "loss_kl_init", "loss_kl_dynamics", "elbo"} <= set(out.keys())
    total = sum(v for k, v in out.items() if k.startswith("loss_"))
    total.backward()
    assert m.dynamics_net.std_net[0].weight.grad is not None  # Sigma(s, a) is learned
    assert m.encoder_net.head.weight.grad is not None
    with pytest.raises(ValueError, match="kl_balance"):
        WorldModelLoss(m, kl_balance=2.0)
    with pytest.raises(ValueError, match="B, T"):
        loss(seqs[0])


def test_inverse_dynamics_term_trains_the_encoder_through_the_inverse_head(squares) -> None:
    m = WorldModel(**SMALL, inverse_head=True)
    seqs = sample_sequences(squares.sequence_buffer(5, 20), 4, 5)
    out = WorldModelLoss(m, inverse_dynamics=10.0)(seqs)
    assert "loss_inverse_dynamics" in out.keys()
    out["loss_inverse_dynamics"].backward()
    assert m.inverse_net[0].weight.grad is not None
    assert m.encoder_net.head.weight.grad.abs().sum() > 0  # the latent is asked to keep a_t
    assert m.decoder_net.fc.weight.grad is None  # only the encoder and the head
    assert "loss_inverse_dynamics" not in WorldModelLoss(m)(seqs).keys()  # off by default
    with pytest.raises(ValueError, match="world_model.build.inverse_head=true"):
        WorldModelLoss(WorldModel(**SMALL), inverse_dynamics=1.0)


def _with_sensors(data: FrameDataset) -> FrameDataset:
    """The squares with the robot's sensor readings: the square's position and its colour."""
    frames = data.frames.clone()
    state = frames.get(keys.STATE)
    xy = state.get("xy")
    state.set("ee_pos", torch.cat([xy, torch.zeros_like(xy[:, :1])], -1))
    state.set("grip", state.get("red").float().unsqueeze(-1))
    return FrameDataset(frames, data.meta)


def test_proprio_head_asks_the_latent_for_the_robots_own_readings(squares, tmp_path: Path
                                                                   ) -> None:
    data = _with_sensors(squares)
    m = WorldModel(**SMALL, proprio_dim=4)
    out = train_world_model(m, data, {**TRAIN, "steps": 30, "proprio": 10.0}, tmp_path)
    assert "loss_proprio" in out and out["loss_proprio"] > 0
    seqs = sample_sequences(data.sequence_buffer(5, 20), 4, 5)
    readings = proprio_readings(seqs, keys.PROPRIO)
    loss = WorldModelLoss(m, proprio=10.0, proprio_mean=readings.mean((0, 1)),
                          proprio_std=readings.std((0, 1)))
    m.zero_grad()
    loss(seqs)["loss_proprio"].backward()
    assert m.encoder_net.head.weight.grad.abs().sum() > 0  # the latent is asked to keep them
    assert m.decoder_net.fc.weight.grad is None
    # the head is only a target: the encoder reads pixels alone, and a model without
    # proprio_dim keeps its old config (old checkpoints still match)
    assert "proprio_dim" not in WorldModel(**SMALL).config
    assert load_world_model(tmp_path / "world_model.pt").proprio_net is not None


def test_latent_proprio_head_makes_the_readings_the_first_latent_coordinates(squares,
                                                                            tmp_path: Path
                                                                            ) -> None:
    data = _with_sensors(squares)
    m = WorldModel(**SMALL, proprio_dim=4, proprio_head="latent")
    z = torch.randn(3, SMALL["latent_dim"])
    assert torch.equal(m.proprio_net(z), z[:, :4])  # no head: the coordinates themselves
    assert not list(m.proprio_net.parameters())
    torch.manual_seed(0)
    train_world_model(m, data, {**TRAIN, "steps": 150, "proprio": 100.0}, tmp_path)
    loaded = load_world_model(tmp_path / "world_model.pt")
    assert loaded.config["proprio_head"] == "latent"
    # after training, the encoder's first coordinate follows the square's x reading
    frames = data.frames[:200]
    with torch.no_grad():
        loc = loaded.encode(frames.get(keys.PIXELS))[0]
    x = frames.get(keys.STATE).get("xy")[:, 0]
    assert torch.corrcoef(torch.stack([loc[:, 0], x]))[0, 1] > 0.5
    assert "proprio_head" not in WorldModel(**SMALL, proprio_dim=4).config
    with pytest.raises(ValueError, match="proprio_dim <= latent_dim"):
        WorldModel(**SMALL, proprio_head="latent")
    with pytest.raises(ValueError, match="unknown proprio_head 'conv'"):
        WorldModel(**SMALL, proprio_dim=4, proprio_head="conv")


def test_online_fine_tuning_keeps_the_proprio_targets(squares, tmp_path: Path) -> None:
    """Algorithm 1's retraining (LatentModel.fit on D ∪ online frames) keeps training the
    proprio term on the robot's readings, and hands the model no other state."""
    from avid_rl.runs.components import LatentModel

    frames = _with_sensors(squares).frames.to_tensordict()
    frames.get(keys.STATE).set("cup_pos", torch.zeros(frames.shape[0], 3))
    m = WorldModel(**SMALL, proprio_dim=4, proprio_head="latent")
    model = LatentModel(m, {**TRAIN, "proprio": 10.0, "proprio_keys": list(keys.PROPRIO),
                            "seed": 0}, tmp_path)
    before = m.encoder_net.head.weight.detach().clone()
    model.fit(frames, 2)
    assert not torch.equal(m.encoder_net.head.weight, before)
    assert keys.model_columns(frames)[-2:] == [(keys.STATE, "ee_pos"), (keys.STATE, "grip")]
    assert keys.model_columns(frames.exclude(keys.STATE)) == list(keys.MODEL_KEYS)


def test_ensemble_members_fit_on_their_own_bootstrap_and_survive_a_checkpoint(
        squares, tmp_path: Path) -> None:
    """world_model.build.ensemble: the refit fits every member from its own initialisation,
    so each rolls the latents out about as well as the model's own head, yet they differ;
    a checkpoint keeps them."""
    torch.manual_seed(0)
    m = WorldModel(**SMALL, ensemble=2)
    untrained = [p.detach().clone() for p in m.dynamics_members.parameters()]
    metrics = train_world_model(m, squares, {**TRAIN, "refit_steps": 150, "refit_horizon": 4},
                                tmp_path)
    assert m.num_members == 3 and m.config["ensemble"] == 2
    trained = list(m.dynamics_members.parameters())
    assert not any(torch.equal(a, b) for a, b in zip(untrained, trained, strict=True))
    errors = [metrics["refit_rel_error"], metrics["member_1_refit_rel_error"],
              metrics["member_2_refit_rel_error"]]
    assert max(errors) < 3 * min(errors), errors
    loaded = load_world_model(tmp_path / "world_model.pt")
    z, a = torch.randn(5, SMALL["latent_dim"]), torch.randn(5, 4)
    with torch.no_grad():
        steps = [loaded.transition(z, a, k) for k in range(3)]
        assert torch.allclose(steps[2], m.transition(z, a, 2))
    assert not torch.allclose(steps[1], steps[2])
    assert "ensemble" not in WorldModel(**SMALL).config  # absent at 0: old checkpoints match
    with pytest.raises(ValueError, match="member 3 is not one"):
        loaded.transition(z, a, 3)
    for bad in (-1, True, 1.5):
        with pytest.raises(ValueError, match="ensemble must be an int"):
            WorldModel(**SMALL, ensemble=bad)


def test_online_fine_tuning_refits_in_proportion(squares, tmp_path: Path, monkeypatch) -> None:
    """Algorithm 1's retraining runs the ELBO, whose one-step fit would undo a refit of the
    mean dynamics, so it refits too, for the pre-training's share of refit steps."""
    import avid_rl.world_model.train as wm_train
    from avid_rl.runs.components import LatentModel

    seen = []
    monkeypatch.setattr(wm_train, "refit_mean_dynamics",
                        lambda *a, **kw: seen.append(kw["steps"]) or {"refit_rel_error": 1.0})
    frames = squares.frames.to_tensordict()
    LatentModel(WorldModel(**SMALL), {**TRAIN, "steps": 50, "refit_steps": 100, "seed": 0,
                                      "refit_horizon": 4}, tmp_path / "on").fit(frames, 10)
    LatentModel(WorldModel(**SMALL), {**TRAIN, "steps": 50, "seed": 0},
                tmp_path / "off").fit(frames, 10)
    assert seen == [20]  # 10 of 50 ELBO steps: 20 of 100 refit steps; none when off


def test_with_proprio_off_the_readings_change_no_weight(squares, tmp_path: Path) -> None:
    """Retraining now carries the readings along; a model without the proprio term must
    train exactly as before on them (so runs with it off are unchanged)."""
    from avid_rl.runs.components import LatentModel

    frames = _with_sensors(squares).frames.to_tensordict()
    weights = []
    for i, data in enumerate((frames, frames.exclude(keys.STATE))):
        torch.manual_seed(0)
        m = WorldModel(**SMALL)
        LatentModel(m, {**TRAIN, "seed": 0}, tmp_path / str(i)).fit(data, 3)
        weights.append(torch.cat([p.detach().flatten() for p in m.parameters()]))
    assert torch.equal(*weights)


@pytest.mark.parametrize("names, match", [(("cup_pos",), "privileged state"),
                                           (("ee_pos", "cup_grasped"), "privileged state")])
def test_proprio_refuses_state_that_is_not_the_robots_own_sensors(squares, tmp_path: Path,
                                                                   names, match) -> None:
    with pytest.raises(ValueError, match=match):
        train_world_model(WorldModel(**SMALL, proprio_dim=4), _with_sensors(squares),
                          {**TRAIN, "proprio": 1.0, "proprio_keys": list(names)}, tmp_path)
    with pytest.raises(ValueError, match="build.proprio_dim"):
        WorldModelLoss(WorldModel(**SMALL), proprio=1.0, proprio_mean=torch.zeros(4),
                       proprio_std=torch.ones(4))
    with pytest.raises(ValueError, match="no state"):  # frames without the readings
        train_world_model(WorldModel(**SMALL, proprio_dim=4), squares,
                          {**TRAIN, "proprio": 1.0}, tmp_path / "x")


def test_elbo_increases_and_artefacts_are_written(squares, tmp_path: Path) -> None:
    torch.manual_seed(0)
    m = WorldModel(**SMALL)
    fixed = sample_sequences(squares.sequence_buffer(6, 48, torch.Generator().manual_seed(5)), 8, 6)
    lossf = WorldModelLoss(m)
    torch.manual_seed(1)
    before = float(lossf(fixed)["elbo"])
    result = train_world_model(m, squares, {**TRAIN, "steps": 50, "lr": 2e-3, "pictures": True},
                               tmp_path)
    torch.manual_seed(1)
    after = float(lossf(fixed)["elbo"])
    assert after > before + 100, (before, after)  # nats per frame; an untrained decoder is far off
    assert result["step"] == 50
    assert (tmp_path / "predictions_000050.png").is_file()
    assert (tmp_path / "reconstructions_000050.png").is_file()
    csvs = list(tmp_path.rglob("elbo.csv"))
    assert csvs and len(csvs[0].read_text().splitlines()) == 10  # logged every 5 steps


def test_checkpoint_round_trip_weights_only(squares, tmp_path: Path) -> None:
    m = WorldModel(**SMALL)
    train_world_model(m, squares, {**TRAIN, "steps": 3}, tmp_path)
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert state["step"] == 3 and "optimizer" in state
    back = load_world_model(tmp_path / "world_model.pt").eval()
    m.eval()
    px = squares.frames["pixels"][:4]
    assert torch.equal(back.encode(px)[0], m.encode(px)[0])
    with pytest.raises(FileNotFoundError, match="nowhere"):
        load_world_model(tmp_path / "nowhere.pt")


def test_resume_continues_step_count_and_trajectory(squares, tmp_path: Path) -> None:
    cfg = {**TRAIN, "checkpoint_every": 3}
    straight = WorldModel(**SMALL)
    torch.manual_seed(0)
    straight.load_state_dict(WorldModel(**SMALL).state_dict())
    init = {k: v.clone() for k, v in straight.state_dict().items()}
    train_world_model(straight, squares, {**cfg, "steps": 6}, tmp_path / "a")

    part = WorldModel(**SMALL)
    part.load_state_dict(init)
    train_world_model(part, squares, {**cfg, "steps": 3}, tmp_path / "b")
    resumed = WorldModel(**SMALL)
    out = train_world_model(resumed, squares, {**cfg, "steps": 6}, tmp_path / "b")
    assert out["step"] == 6
    assert torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=True)["step"] == 6
    for k, v in straight.state_dict().items():
        assert torch.allclose(v, resumed.state_dict()[k], atol=1e-5), k
    with pytest.raises(ValueError, match="model config"):
        train_world_model(WorldModel(**{**SMALL, "latent_dim": 4}), squares,
                          {**cfg, "steps": 7}, tmp_path / "b")


def test_evaluate_and_command(squares, tmp_path: Path) -> None:
    m = WorldModel(**SMALL)
    train_world_model(m, squares, {**TRAIN, "steps": 2}, tmp_path / "wm")
    res = evaluate_world_model(m, squares, k=3)
    for key in ("recon_mse", "pred_latent_mse", "pred_pixel_mse", "pred_pixel_mse_3"):
        assert key in res and res[key] >= 0
    # the planning figure: open-loop error in units of the latent's own spread
    assert res["latent_variance"] > 0
    for j in (1, 2, 3):
        assert res[f"pred_latent_rel_{j}"] == pytest.approx(
            res[f"pred_latent_mse_{j}"] / res["latent_variance"])
    assert res["pred_latent_rel"] == res["pred_latent_rel_3"]
    save_frames(tmp_path / "held", squares.frames, {"kind": "test"})
    evaluate_command(str(tmp_path / "wm" / "world_model.pt"), str(tmp_path / "held"), k=3,
                     out=str(tmp_path / "ev"))
    js = json.loads((tmp_path / "ev" / "world_model_eval.json").read_text())
    assert js["k"] == 3 and js["windows"] > 0
    rows = (tmp_path / "ev" / "world_model_eval.csv").read_text().splitlines()
    assert len(rows) == 4 and "pred_latent_rel" in rows[0]
    with pytest.raises(ValueError, match="frames"):
        evaluate_world_model(m, squares, k=40)


def test_world_model_held_out_episodes_are_never_trained_on() -> None:
    """One split for every held-out world-model figure (phase, ladder, benchmarks)."""
    from avid_rl.runs.phases import world_model_split

    data = moving_square_dataset(num_episodes=25, length=4, image_size=16, seed=0)
    train, held = world_model_split(data)
    train_eps = set(train.frames.get(keys.EPISODE).tolist())
    held_eps = set(held.frames.get(keys.EPISODE).tolist())
    assert held_eps == {9, 19} and not train_eps & held_eps
    assert len(train) + len(held) == len(data)


def test_classifiers_separate_two_clusters(tmp_path: Path) -> None:
    g = torch.Generator().manual_seed(0)
    D = 6
    centre = torch.zeros(D)
    centre[0] = 2.0
    pos = centre + 0.5 * torch.randn(40, D, generator=g)
    neg = -centre + 0.5 * torch.randn(400, D, generator=g)
    c = StageClassifiers(num_stages=2, latent_dim=D, hidden=[16], steps=300, seed=0)
    c.add_positives(1, pos[:10])  # few positives, many negatives: the loss is balanced
    c.set_background(neg[:300])
    c.add_positives(2, neg[:5] * 0 + 5.0)  # stage 2 elsewhere (a negative for stage 1)
    losses = c.fit()
    assert torch.isnan(torch.tensor(losses[0]))  # stage 0 has no positives: left alone
    acc = accuracy(c, 1, pos[10:], neg[300:])
    assert acc["balanced_accuracy"] > 0.95, acc
    lat = torch.cat([pos[10:], neg[300:]])
    labels = torch.cat([torch.ones(30), torch.zeros(100)]).long()
    pr = precision_recall(c, lat, labels, stage=1)
    assert pr["precision"] > 0.9 and pr["recall"] > 0.9, pr
    assert (c.log_prob(lat, 1) <= 0).all() and c.prob(lat, 1).shape == (130,)
    c.add_negatives(1, pos[:1])
    assert c.num_examples(1) == (10, 300 + 1 + 5)
    torch.save(c.state_dict(), tmp_path / "c.pt")
    c2 = StageClassifiers(num_stages=2, latent_dim=D, hidden=[16])
    c2.load_state_dict(torch.load(tmp_path / "c.pt", weights_only=True))
    assert torch.equal(c2.logits(lat, 1), c.logits(lat, 1))
    assert len(c2.positives[1]) == 10
    with pytest.raises(ValueError, match="stage"):
        c.prob(lat, 3)



def test_classifier_initial_weights_depend_on_the_seed_only() -> None:
    """The same config gives the same classifiers whatever the process drew before."""
    torch.manual_seed(1)
    a = StageClassifiers(num_stages=2, latent_dim=4, hidden=[8], seed=3)
    torch.rand(100)  # e.g. a world model trained in this process first
    b = StageClassifiers(num_stages=2, latent_dim=4, hidden=[8], seed=3)
    c = StageClassifiers(num_stages=2, latent_dim=4, hidden=[8], seed=4)
    z = torch.randn(5, 4)
    with torch.no_grad():
        assert torch.equal(a.logits(z, 1), b.logits(z, 1))
        assert not torch.equal(a.logits(z, 1), c.logits(z, 1))
    state = torch.get_rng_state()
    StageClassifiers(num_stages=2, latent_dim=4, seed=3)
    assert torch.equal(torch.get_rng_state(), state)  # the global stream is left alone

@pytest.mark.parametrize("head", ["mlp", "quadratic"])
def test_soft_labelled_positives_teach_a_graded_score(head: str, tmp_path: Path) -> None:
    """classifier.train.approach_decay: positives with targets below 1 (frames of the demo's
    approach) get a C between the goal's and the negatives', in the order of their targets,
    and their targets survive a checkpoint."""
    g = torch.Generator().manual_seed(0)
    D = 2
    at = torch.tensor([[2.0, 0.0], [1.0, 0.0], [0.5, 0.0]])  # goal, then two approach points

    def around(x: torch.Tensor, n: int) -> torch.Tensor:
        return x + 0.05 * torch.randn(n, D, generator=g)

    c = StageClassifiers(num_stages=1, latent_dim=D, hidden=[16], steps=1500, seed=0, head=head)
    c.add_positives(1, around(at[0], 10))
    c.add_positives(1, torch.cat([around(at[1], 10), around(at[2], 10)]),
                    torch.tensor([0.5] * 10 + [0.1] * 10))
    c.set_background(around(torch.tensor([-1.0, 0.0]), 200))
    c.fit()
    with torch.no_grad():
        p, far = c.prob(at, 1), float(c.prob(torch.tensor([-1.0, 0.0]), 1))
    assert p[0] > p[1] > p[2] > far, p
    assert p[0] > 0.8 and 0.2 < p[1] < 0.8 and p[2] < 0.4, p  # taught 1, 0.5 and 0.1
    torch.save(c.state_dict(), tmp_path / "c.pt")
    c2 = StageClassifiers(num_stages=1, latent_dim=D, hidden=[16], head=head)
    c2.load_state_dict(torch.load(tmp_path / "c.pt", weights_only=True))
    assert torch.equal(c2.positive_targets[1], c.positive_targets[1])
    assert c2.positive_targets[1][:10].eq(1).all()  # instruction images stay hard positives
    with pytest.raises(ValueError, match="targets"):
        c.add_positives(1, at[:2], torch.tensor([0.5]))
    with pytest.raises(ValueError, match=r"\(0, 1\]"):
        c.add_positives(1, at[:1], torch.tensor([0.0]))


def test_success_heads_pass_alpha_where_soft_labels_pull_the_reward_below_it() -> None:
    """classifier.build.success_heads: soft-labelled frames that look like the goal pull a
    single head below alpha on the goal itself; the separate success head (hard positives
    only) answers prob() above it, while log_prob() (the reward) keeps the soft slope."""
    g = torch.Generator().manual_seed(0)
    D = 2
    goal, near, far = torch.tensor([2.0, 0.0]), torch.tensor([1.0, 0.0]), torch.tensor([-1.0, 0.0])

    def around(x: torch.Tensor, n: int, spread: float = 0.05) -> torch.Tensor:
        return x + spread * torch.randn(n, D, generator=g)

    def fitted(success_heads: bool) -> StageClassifiers:
        c = StageClassifiers(num_stages=1, latent_dim=D, hidden=[16], steps=1500, seed=0,
                             success_heads=success_heads)
        c.add_positives(1, around(goal, 10))
        # the approach: half on top of the goal (the frame just before it looks the same)
        c.add_positives(1, torch.cat([around(goal, 20), around(near, 20)]),
                        torch.tensor([0.3] * 20 + [0.1] * 20))
        c.set_background(around(far, 200))
        c.fit()
        return c

    single, split = fitted(False), fitted(True)
    with torch.no_grad():
        assert float(single.prob(goal, 1)) < 0.8  # the paper's alpha is out of reach
        assert float(split.prob(goal, 1)) > 0.8
        reward = split.log_prob(torch.stack([goal, near, far]), 1)
    assert reward[0] > reward[1] > reward[2], reward  # the reward still says "closer"
    assert torch.allclose(split.log_prob(goal, 1), single.log_prob(goal, 1), atol=0.3)
    state = split.state_dict()
    assert any(k.startswith("success.") for k in state)
    again = StageClassifiers(num_stages=1, latent_dim=D, hidden=[16], success_heads=True)
    again.load_state_dict(state)
    assert torch.allclose(again.prob(goal, 1), split.prob(goal, 1))


def test_reward_both_adds_the_success_heads_say_at_the_goal() -> None:
    """classifier.build.reward=both: the open fingers beside a handle are soft approach
    positives, so the soft head alone scores them like the grasp; adding the success
    head's log C makes the planner's reward prefer the grasp there and keeps its slope far
    away. reward=success reads the success head alone; both need success heads."""
    g = torch.Generator().manual_seed(0)
    D = 2  # (distance to the handle, finger closure)
    grasp, open_at, near, far = (torch.tensor(v) for v in
                                 ([0.0, 1.0], [0.0, 0.0], [1.0, 0.0], [3.0, 0.0]))

    def around(x: torch.Tensor, n: int) -> torch.Tensor:
        return x + 0.05 * torch.randn(n, D, generator=g)

    def fitted(reward: str) -> StageClassifiers:
        c = StageClassifiers(num_stages=1, latent_dim=D, hidden=[16], steps=1500, seed=0,
                             success_heads=True, reward=reward)
        c.add_positives(1, around(grasp, 10))
        c.add_positives(1, torch.cat([around(open_at, 30), around(near, 20)]),
                        torch.tensor([0.9] * 30 + [0.5] * 20))
        # random robot frames: far away (either grip), and a few beside the handle
        c.set_background(torch.cat([around(far, 200), around(torch.tensor([3.0, 1.0]), 50),
                                    around(open_at, 10)]))
        c.fit()
        return c

    both = fitted("both")
    points = torch.stack([grasp, open_at, near, far])
    with torch.no_grad():
        soft = torch.nn.functional.logsigmoid(both.logits(points, 1))
        success = torch.log(both.prob(points, 1))
        reward = both.log_prob(points, 1)
        assert torch.allclose(reward, soft + success, atol=1e-4)
        assert reward[0] > reward[1] + 1.0, reward  # the grasp beats the open fingers
        assert reward[1] > reward[3] and reward[2] > reward[3], reward  # still a slope
        both.reward = "success"
        assert torch.allclose(both.log_prob(points, 1), success, atol=1e-4)
    with pytest.raises(ValueError, match="success_heads=true"):
        StageClassifiers(num_stages=1, latent_dim=D, reward="both")
    with pytest.raises(ValueError, match="reward must be one of"):
        StageClassifiers(num_stages=1, latent_dim=D, success_heads=True, reward="max")


def test_quadratic_head_scores_fall_off_away_from_the_goal() -> None:
    """head=quadratic: separates like the MLP, and log C only falls along any ray leaving
    the goal's centre (the planner cannot find a far-away region that scores high)."""
    g = torch.Generator().manual_seed(0)
    D = 6
    centre = torch.zeros(D)
    centre[0] = 2.0
    pos = centre + 0.3 * torch.randn(40, D, generator=g)
    neg = 2.0 * torch.randn(600, D, generator=g)
    neg = neg[(neg - centre).norm(dim=-1) > 1.5]
    c = StageClassifiers(num_stages=1, latent_dim=D, head="quadratic", steps=600, lr=1e-2,
                         seed=0)
    c.add_positives(1, pos[:10])
    c.set_background(neg[:-100])
    c.fit(stages=[1])
    acc = accuracy(c, 1, pos[10:], neg[-100:])
    assert acc["balanced_accuracy"] > 0.9, acc
    head = c.heads[1]
    goal = head.centre * c.input_scale[1] + c.input_loc[1]  # the centre in latent units
    rays = torch.randn(16, D, generator=g)
    scale = torch.tensor([0.5, 1.0, 2.0, 4.0, 8.0])
    points = goal + scale[:, None, None] * rays[None]
    lp = c.log_prob(points, 1).detach()  # [5 scales, 16 rays]
    assert (lp[1:] <= lp[:-1] + 1e-6).all()
    assert (lp[-1] < -5).all()
    with pytest.raises(ValueError, match="head"):
        StageClassifiers(num_stages=1, latent_dim=D, head="rbf")

class PixelEnv(EnvBase):
    """A tiny env emitting uint8 64×64×3 pixels (stands in for AvidEnv)."""

    def __init__(self) -> None:
        super().__init__(batch_size=torch.Size([]))
        self.observation_spec = Composite(
            pixels=Bounded(0, 255, (64, 64, 3), dtype=torch.uint8))
        self.action_spec = Bounded(-1.0, 1.0, (4,))
        self.reward_spec = Unbounded((1,))
        self.t = 0

    def _obs(self) -> torch.Tensor:
        return torch.full((64, 64, 3), (self.t * 10) % 255, dtype=torch.uint8)

    def _reset(self, tensordict=None):
        self.t = 0
        return TensorDict({"pixels": self._obs(), "done": torch.zeros(1, dtype=torch.bool),
                           "terminated": torch.zeros(1, dtype=torch.bool)}, [])

    def _step(self, tensordict):
        self.t += 1
        return TensorDict({"pixels": self._obs(), "reward": torch.zeros(1),
                           "done": torch.zeros(1, dtype=torch.bool),
                           "terminated": torch.zeros(1, dtype=torch.bool)}, [])

    def _set_seed(self, seed):
        return seed


def test_transforms_in_transformed_env() -> None:
    model = WorldModel(latent_dim=8, image_size=64, channels=4, dynamics_hidden=[16]).eval()
    clf = StageClassifiers(num_stages=2, latent_dim=8)
    reward = ClassifierReward(clf, stage=1)
    env = TransformedEnv(PixelEnv(), LatentEncode(model))
    env.append_transform(reward)
    check_env_specs(env)
    assert env.observation_spec["latent"].shape == (8,)
    roll = env.rollout(4)
    assert roll["latent"].shape == (4, 8) and roll["pixels"].dtype == torch.uint8
    assert torch.allclose(roll["next", "reward"], clf.log_prob(roll["next", "latent"], 1)[:, None])
    reward.stage = 2
    roll2 = env.rollout(4)
    assert torch.allclose(roll2["next", "reward"],
                          clf.log_prob(roll2["next", "latent"], 2)[:, None])
    with pytest.raises(ValueError, match="stage"):
        reward.stage = 5
    sample_env = TransformedEnv(PixelEnv(), LatentEncode(model, mode="sample"))
    td = sample_env.reset()
    assert not torch.equal(td["latent"], model.encode(td["pixels"])[0])
    with pytest.raises(ValueError, match="mode"):
        LatentEncode(model, mode="mode")


def test_hydra_configs_build() -> None:
    cfg = OmegaConf.create({
        "seed": 0, "device": "cpu", "env": {"image_size": 32}, "task": {"num_stages": 3},
        "world_model": OmegaConf.load(CONF / "world_model" / "default.yaml"),
        "classifier": OmegaConf.load(CONF / "classifier" / "default.yaml"),
    })
    cfg.world_model.build.latent_dim = 16
    model = instantiate(cfg.world_model.build)
    assert isinstance(model, WorldModel) and model.latent_dim == 16 and model.image_size == 32
    clf = instantiate(cfg.classifier.build)
    assert clf.num_stages == 3 and clf.latent_dim == 16
    train = OmegaConf.to_container(cfg.world_model.train, resolve=True)
    from avid_rl.world_model.train import DEFAULT_TRAIN

    assert set(train) == set(DEFAULT_TRAIN)


def test_short_episodes_train_without_pictures(tmp_path: Path) -> None:
    short = moving_square_dataset(num_episodes=4, length=5, image_size=32, seed=2)
    m = WorldModel(**SMALL)
    out = train_world_model(m, short, {**TRAIN, "steps": 2, "seq_len": 4, "prediction_k": 8},
                            tmp_path)
    assert out["step"] == 2
    with pytest.raises(ValueError, match="seq_len"):
        train_world_model(m, short, {**TRAIN, "steps": 2, "seq_len": 6, "resume": False},
                          tmp_path / "x")
    with pytest.raises(ValueError, match="unknown"):
        train_world_model(m, short, {"stepz": 3}, tmp_path / "y")


def test_refit_lowers_the_open_loop_error_and_trains_only_the_mean_head(squares) -> None:
    from avid_rl.world_model.train import _open_loop_windows, refit_mean_dynamics

    torch.manual_seed(0)
    m = WorldModel(**SMALL)
    before = {n: p.detach().clone() for n, p in m.named_parameters()}
    idx = _open_loop_windows(squares, 4)
    px, act = squares.frames.get(keys.PIXELS), squares.frames.get(keys.ACTION).float()

    def open_loop_error() -> float:
        with torch.no_grad():
            means = m.encode(px)[0]
            pred = m.open_loop(px[idx[:, 0]], act[idx[:, :-1]])
            return float((pred[:, -1] - means[idx[:, -1]]).pow(2).mean())

    start = open_loop_error()
    out = refit_mean_dynamics(m, squares, steps=150, horizon=4, batch_size=16, lr=3e-3)
    assert open_loop_error() < 0.5 * start
    assert set(out) == {"refit_rel_error", "refit_rel_error_1"}
    changed = {n for n, p in m.named_parameters() if not torch.equal(p, before[n])}
    assert changed and all(n.startswith("dynamics_net.mean_net") for n in changed), changed
    with pytest.raises(ValueError, match="refit_horizon=20"):
        refit_mean_dynamics(m, squares, steps=1, horizon=20)


def test_training_refits_only_when_asked(squares, tmp_path: Path) -> None:
    plain = train_world_model(WorldModel(**SMALL), squares, {**TRAIN, "steps": 4}, tmp_path / "a")
    assert "refit_rel_error" not in plain
    refit = train_world_model(WorldModel(**SMALL), squares,
                              {**TRAIN, "steps": 4, "refit_steps": 3, "refit_horizon": 4},
                              tmp_path / "b")
    assert refit["refit_rel_error"] > 0
    with pytest.raises(ValueError, match="refit_horizon=12"):  # before any ELBO step
        train_world_model(WorldModel(**SMALL), squares,
                          {**TRAIN, "refit_steps": 3, "refit_horizon": 12}, tmp_path / "c")
    with pytest.raises(ValueError, match="refit_lr"):
        train_world_model(WorldModel(**SMALL), squares, {**TRAIN, "refit_lr": 0}, tmp_path / "d")


def test_overshoot_trains_only_the_mean_dynamics(squares) -> None:
    from avid_rl.world_model.train import sample_sequences

    torch.manual_seed(0)
    m = WorldModel(**SMALL)
    loss_fn = WorldModelLoss(m, overshoot=1.0)
    seqs = sample_sequences(squares.sequence_buffer(4, 16), 4, 4)
    out = loss_fn(seqs)
    assert "loss_overshoot" in out.keys() and float(out["loss_overshoot"].detach()) > 0
    out["loss_overshoot"].backward()
    grads = {n: p.grad for n, p in m.named_parameters() if p.grad is not None}
    assert grads and all(n.startswith("dynamics_net.mean_net") for n in grads), sorted(grads)
    assert "loss_overshoot" not in WorldModelLoss(m)(seqs).keys()  # off: the paper's ELBO
    with pytest.raises(ValueError, match="overshoot"):
        WorldModelLoss(m, overshoot=-1.0)


def test_foreground_weight_counts_only_the_pixels_unlike_the_background(squares) -> None:
    pixels = squares.frames.get("pixels")
    background = median_frame(pixels)
    # the square moves between frames, so the median is the empty scene, not a square
    assert background.shape == (3, 32, 32)
    assert float((background - pixels_to_float(pixels[0])).abs().amax(0).gt(0.1).float().mean()
                 ) > 0  # the first frame's square is foreground
    assert float(background.std()) < float(pixels_to_float(pixels[0]).std())
    torch.manual_seed(0)
    m = WorldModel(**SMALL)
    seqs = sample_sequences(squares.sequence_buffer(4, 16), 4, 4)
    torch.manual_seed(1)
    plain = WorldModelLoss(m)(seqs)
    torch.manual_seed(1)
    weighted = WorldModelLoss(m, foreground_weight=50.0, background=background)(seqs)
    # the same sample: only the reconstruction term grows, the reported ELBO is the paper's
    assert float(weighted["loss_reconstruction"].detach()) > float(
        plain["loss_reconstruction"].detach())
    assert torch.allclose(weighted["elbo"], plain["elbo"])
    assert torch.allclose(weighted["loss_kl_dynamics"], plain["loss_kl_dynamics"])
    torch.manual_seed(1)
    # a background equal to nothing in the frames (all pixels foreground) scales the error
    # term of the reconstruction exactly by 1 + weight
    everywhere = WorldModelLoss(m, foreground_weight=1.0, background=torch.full((3, 32, 32), 5.0)
                                )(seqs)
    const = 32 * 32 * 3 * (math.log(0.1) + 0.5 * math.log(2 * math.pi))
    assert torch.allclose(everywhere["loss_reconstruction"] - const,
                          2 * (plain["loss_reconstruction"] - const), rtol=1e-4)
    with pytest.raises(ValueError, match="background"):
        WorldModelLoss(m, foreground_weight=1.0)
    with pytest.raises(ValueError, match="background must be"):
        WorldModelLoss(m, foreground_weight=1.0, background=torch.zeros(3, 16, 16))
    with pytest.raises(ValueError, match="foreground_weight"):
        WorldModelLoss(m, foreground_weight=-1.0)


def _near_miss_set(near_in_background: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """10 positives at 0, ``near_in_background`` near misses 1 away and 5,000 easy negatives."""
    g = torch.Generator().manual_seed(0)
    D = 4
    pos = 0.1 * torch.randn(10, D, generator=g)
    near = 0.1 * torch.randn(50, D, generator=g)
    near[:, 0] += 1.0
    far = 4.0 + torch.randn(5000, D, generator=g)
    return pos, near, torch.cat([far, near[:near_in_background]])


@pytest.mark.parametrize("share", [0.0, 0.5])
def test_labelled_negatives_share_makes_a_few_key_presses_count(share: float) -> None:
    """classifier.build.labelled_negative_share: three "no" frames next to the goal, among
    5,000 background frames, move C only when a share of each batch is drawn from them."""
    pos, near, background = _near_miss_set(0)
    c = StageClassifiers(num_stages=1, latent_dim=4, hidden=[16], steps=400, seed=0,
                         labelled_negative_share=share)
    c.add_positives(1, pos)
    c.set_background(background)
    c.add_negatives(1, near[:3])
    c.fit(stages=[1])
    with torch.no_grad():
        c_near, c_pos = c.prob(near, 1), c.prob(pos, 1)
    if share == 0.0:
        assert bool((c_near > 0.9).all()), c_near  # the paper's uniform draw: drowned out
    else:
        assert bool((c_near < 0.5).all()) and bool((c_pos > 0.7).all()), (c_near, c_pos)


def test_hard_negative_mining_lowers_c_on_near_misses() -> None:
    """classifier.build.hard_negatives: near misses that are 1 % of the background get a
    lower C when each batch keeps the negatives C scores highest, positives still above."""
    pos, near, background = _near_miss_set(50)
    medians = {}
    for m in (1, 16):
        c = StageClassifiers(num_stages=1, latent_dim=4, hidden=[16], steps=400, seed=0,
                             hard_negatives=m)
        c.add_positives(1, pos)
        c.set_background(background)
        c.fit(stages=[1])
        with torch.no_grad():
            medians[m] = float(c.prob(near, 1).median())
            assert bool((c.prob(pos, 1) > 0.8).all())
    assert medians[1] > 0.9 and medians[16] < 0.8, medians


@pytest.mark.parametrize("prior", [0.0, 0.1])
def test_unlabelled_prior_lets_c_fire_on_the_robots_own_unlabelled_successes(prior: float
                                                                            ) -> None:
    """classifier.build.unlabelled_prior: ten positives carry a small offset (the
    translation's look); a tenth of the background is the same success without it (random
    frames with the cup in the gripper). As negatives (the paper) they get C below 0.5;
    as unlabelled with the prior, above it, while the rest of the background stays low."""
    g = torch.Generator().manual_seed(0)
    D = 4
    pos = 0.1 * torch.randn(10, D, generator=g)
    pos[:, 1] += 1.0
    successes = 0.1 * torch.randn(500, D, generator=g)
    far = 3.0 + torch.randn(4500, D, generator=g)
    c = StageClassifiers(num_stages=1, latent_dim=D, hidden=[64], steps=1000, seed=0,
                         unlabelled_prior=prior)
    c.add_positives(1, pos)
    c.set_background(torch.cat([far, successes]))
    c.fit(stages=[1])
    with torch.no_grad():
        on_successes, on_far = float(c.prob(successes, 1).median()), c.prob(far, 1)
    assert float((on_far > 0.5).float().mean()) < 0.05, on_far
    if prior == 0.0:
        assert on_successes < 0.3, on_successes
    else:
        assert on_successes > 0.7, on_successes


def _squares(corners: torch.Tensor, channel: int, g: torch.Generator) -> torch.Tensor:
    """uint8 [N, 16, 16, 3] noisy images, each with a 2 x 2 square of ``channel`` at a
    corner."""
    images = torch.randint(0, 60, (len(corners), 16, 16, 3), generator=g).to(torch.uint8)
    for i, (y, x) in enumerate(corners.tolist()):
        images[i, y:y + 2, x:x + 2, channel] = 255
    return images


@pytest.mark.parametrize("shift", [0, 3])
def test_image_shift_lets_c_fire_on_a_goal_a_few_pixels_off(shift: int) -> None:
    """classifier.build.image_shift: ten positives (a red square at ten places) against
    red squares at least 6 pixels from all of them and blue squares anywhere. Without
    shifts C knows the ten places' pixels only and stays below 0.5 on the red square two
    pixels off each (measured 0.10); with shifts of up to 3 pixels it passes 0.5 there
    (0.99), and the background stays below 0.5 either way."""
    g = torch.Generator().manual_seed(0)
    corners = torch.randint(5, 10, (10, 2), generator=g)
    candidates = torch.randint(0, 15, (6000, 2), generator=g)
    apart = (candidates[:, None] - corners[None]).abs().amax(-1).amin(1) >= 6
    background = torch.cat([_squares(candidates[apart][:1000], 0, g),
                            _squares(torch.randint(0, 15, (1000, 2), generator=g), 2, g)])
    c = StageClassifiers(num_stages=1, latent_dim=16 * 16 * 3, hidden=[16], steps=600,
                         seed=0, image_shift=shift, positive_copies=8 if shift else 1)
    c.add_positives(1, _squares(corners, 0, g))
    c.set_background(background)

    def encode(x: torch.Tensor) -> torch.Tensor:
        return x.float().flatten(1) / 255

    c.fit(encode, stages=[1])
    with torch.no_grad():
        near = _squares(corners + torch.tensor([2, -2]), 0, g)
        on_near = float(c.prob(encode(near), 1).median())
        on_background = c.prob(encode(background), 1)
    assert float((on_background > 0.5).float().mean()) < 0.05, on_background
    if shift:
        assert on_near > 0.5, on_near
    else:
        assert on_near < 0.5, on_near


def test_image_shift_needs_images_and_an_encoder() -> None:
    c = StageClassifiers(num_stages=1, latent_dim=4, image_shift=2)
    c.add_positives(1, torch.randn(5, 4))
    c.set_background(torch.randn(50, 4))
    with pytest.raises(ValueError, match="image_shift needs images"):
        c.fit(stages=[1])


@pytest.mark.parametrize("mode", [True, "hard"])
def test_hard_mode_keeps_the_next_stages_soft_positives_out_of_c_negatives(mode) -> None:
    """classifier.build.other_positives_as_negatives=hard: stage 2's soft approach frames
    lie where stage 1 is done (gripping the handle as the drawer comes out). Taken as C_1's
    negatives (true, every other positive) they pull C_1 down on its own goal region; with
    "hard" only the other stages' label-1 positives are C_1's negatives, and C_1 stays high
    there (measured over seeds 0-4: 0.62-0.64 with true, 0.82-0.90 with "hard"). Stage 2's
    instruction images (label 1) stay C_1's negatives either way."""
    g = torch.Generator().manual_seed(0)
    goal1 = torch.tensor([3.0, 0.0, 0.0, 0.0])
    goal2 = torch.tensor([0.0, 3.0, 0.0, 0.0])
    c = StageClassifiers(num_stages=2, latent_dim=4, hidden=[16], steps=400, seed=0,
                         hard_negatives=4, other_positives_as_negatives=mode)
    c.add_positives(1, goal1 + 0.3 * torch.randn(10, 4, generator=g))
    c.add_positives(2, goal2 + 0.3 * torch.randn(10, 4, generator=g))
    approach2 = goal1 + 0.3 * torch.randn(60, 4, generator=g)  # stage 1 done on them
    c.add_positives(2, approach2, targets=torch.full((60,), 0.5))
    c.set_background(torch.randn(500, 4, generator=g))
    _, negatives = c.training_images(1)
    assert len(negatives) == 500 + 10 + (60 if mode is True else 0)
    c.fit(stages=[1])
    with torch.no_grad():
        on_goal = float(c.prob(goal1 + 0.3 * torch.randn(50, 4, generator=g), 1).median())
        on_stage2 = float(c.prob(goal2 + 0.3 * torch.randn(50, 4, generator=g), 1).median())
    assert on_stage2 < 0.2, on_stage2
    if mode == "hard":
        assert on_goal > 0.75, on_goal
    else:
        assert on_goal < 0.7, on_goal


@pytest.mark.parametrize("kwargs, match", [({"hard_negatives": 0}, "hard_negatives"),
                                           ({"labelled_negative_share": 1.0},
                                            "labelled_negative_share"),
                                           ({"unlabelled_prior": 1.0}, "unlabelled_prior"),
                                           ({"unlabelled_prior": True}, "unlabelled_prior"),
                                           ({"unlabelled_prior": [0.1]}, "one value per"),
                                           ({"unlabelled_prior": 0.1, "hard_negatives": 4},
                                            "hard_negatives=1"),
                                           ({"image_shift": -1}, "image_shift"),
                                           ({"image_shift": True}, "image_shift"),
                                           ({"image_shift": 1.5}, "image_shift"),
                                           ({"positive_copies": 0}, "positive_copies"),
                                           ({"positive_copies": 4}, "needs image_shift|unless"),
                                           ({"other_positives_as_negatives": "soft"},
                                            "other_positives_as_negatives")])
def test_bad_negative_sampling_is_refused(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        StageClassifiers(num_stages=1, latent_dim=4, **kwargs)


def test_restart_makes_a_refit_independent_of_the_heads_before() -> None:
    """fit(restart=True) draws the heads afresh: a refit after many earlier ones gives the
    same C as one after a single fit (same data, same sampler state), where fine-tuning
    carries every earlier step over (algorithm.retrain.classifier_restart)."""
    pos, near, background = _near_miss_set(0)

    def trained(extra_fits: int) -> StageClassifiers:
        c = StageClassifiers(num_stages=1, latent_dim=4, hidden=[16], steps=200, seed=0)
        c.add_positives(1, pos)
        c.set_background(background)
        for _ in range(1 + extra_fits):
            c.fit(stages=[1])
        return c

    probe = torch.cat([pos, near])
    for restart, same in ((True, True), (False, False)):
        once, many = trained(0), trained(4)
        many.generator.set_state(once.generator.get_state())
        once.fit(stages=[1], restart=restart)
        many.fit(stages=[1], restart=restart)
        with torch.no_grad():
            assert torch.allclose(once.prob(probe, 1), many.prob(probe, 1)) == same

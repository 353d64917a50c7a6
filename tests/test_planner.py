"""Planner contracts: toy problems with known optima, done masking, policy API, configs."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf
from tensordict import TensorDict
from torch import nn

from avid_rl import keys
from avid_rl.planners import LatentCEM, RandomPlanner, TorchRLCEM
from avid_rl.world_model import WorldModel

CONF = Path(__file__).resolve().parent.parent / "conf" / "planner"
D = A = 4
GAIN = 0.1
OPT = torch.tensor([0.5, -0.3, 0.7, 0.0])  # the optimal first action from z0 = 0


pytestmark = pytest.mark.usefixtures("one_thread")



def linear_world_model() -> WorldModel:
    """A WorldModel whose mean dynamics are exactly z' = z + GAIN * a (no hidden layers)."""
    m = WorldModel(latent_dim=D, action_dim=A, image_size=16, channels=4, dynamics_hidden=[])
    lin = m.dynamics_net.mean_net[0]
    with torch.no_grad():
        lin.weight.zero_()
        lin.weight[:, D:] = GAIN * torch.eye(A)
        lin.bias.zero_()
    return m.eval()


class LinearDynamics(nn.Module):
    """The same dynamics as a plain module (exercises the unfused, generic path)."""

    latent_dim = D

    def transition(self, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return z + GAIN * a


def quadratic_reward(goal: torch.Tensor):
    return lambda z: -(z - goal).pow(2).sum(-1)


# Reward on every step: reaching the goal at once (a_1 = OPT, then 0) is the unique optimum.
GOAL = GAIN * OPT


@pytest.mark.parametrize("model_kind,dtype", [("world_model", "float32"), ("plain", "float32"),
                                              ("world_model", "bfloat16")])
def test_cem_first_action_near_optimum(model_kind: str, dtype: str) -> None:
    model = linear_world_model() if model_kind == "world_model" else LinearDynamics()
    cem = LatentCEM(model, quadratic_reward(GOAL), action_dim=A, horizon=3, num_candidates=500,
                    num_elites=50, iterations=15, init_std=0.5, min_std=0.01, matmul_dtype=dtype,
                    seed=0)
    assert cem.fused == (model_kind == "world_model")
    plan = cem.plan(torch.zeros(1, D))
    assert plan.shape == (1, 3, A)
    assert torch.allclose(plan[0, 0], OPT, atol=0.08), plan[0, 0]
    assert plan[0, 1:].abs().max() < 0.15  # nothing left to do after the first step


def test_cem_batched_envs_each_get_their_own_optimum() -> None:
    starts = torch.stack([torch.zeros(D), GAIN * torch.tensor([0.5, -0.3, 0.0, 0.0]),
                          GAIN * torch.tensor([1.0, 0.0, 0.7, 0.5])])
    cem = LatentCEM(linear_world_model(), quadratic_reward(GOAL), action_dim=A, horizon=3,
                    num_candidates=500, num_elites=50, iterations=15, init_std=0.5,
                    min_std=0.01, seed=1)
    first = cem.plan(starts)[:, 0]
    expected = (GOAL - starts) / GAIN
    assert torch.allclose(first, expected, atol=0.08), (first, expected)


def test_fused_rollout_matches_model_transition() -> None:
    torch.manual_seed(0)
    model = WorldModel(latent_dim=8, image_size=16, channels=4, dynamics_hidden=[32, 32]).eval()
    cem = LatentCEM(model, lambda z: z.sum(-1), horizon=4, num_candidates=16, num_elites=4,
                    action_repeat=2)
    z0, acts = torch.randn(5, 8), torch.rand(5, 4, 4) * 2 - 1
    out = torch.empty(8, 5, 8)  # [L, M, D]
    with torch.no_grad():
        cem._rollout(z0, acts, out)
        z, ref = z0, []
        for t in range(8):
            z = model.transition(z, acts[:, t // 2])
            ref.append(z)
    assert torch.allclose(out, torch.stack(ref, 0), atol=1e-5)
    bf = LatentCEM(model, lambda z: z.sum(-1), horizon=4, num_candidates=16, num_elites=4,
                   action_repeat=2, matmul_dtype="bfloat16")
    out_bf = torch.empty(8, 5, 8)
    with torch.no_grad():
        bf._rollout(z0, acts, out_bf, bf._weights(torch.bfloat16))
    assert torch.allclose(out_bf, out, atol=0.1)


def test_rewards_after_predicted_done_are_masked() -> None:
    cem = LatentCEM(LinearDynamics(), lambda z: torch.ones(z.shape[:-1]), action_dim=A,
                    horizon=5, num_candidates=2, num_elites=1,
                    done_fn=lambda z: z[..., 0] > 0.5)
    lat = torch.zeros(1, 2, 5, D)
    lat[0, 0, 2:, 0] = 1.0  # candidate 0 is done from step 2 on; candidate 1 never
    assert cem._returns(lat).tolist() == [[3.0, 5.0]]  # the done step's own reward is kept
    cem.reward_on = "last"
    cem.reward_fn = lambda z: z[..., 1]
    lat[0, 0, 2, 1] = 7.0  # reward at the first done step
    lat[0, 0, 4, 1] = -9.0  # after done: must be ignored
    lat[0, 1, 4, 1] = 2.0
    assert cem._returns(lat).tolist() == [[7.0, 2.0]]


def test_done_masking_changes_the_plan() -> None:
    # Reward +z0 each step, but being past z0 > 0.15 is "done" (episode over): with masking
    # the planner cannot farm reward after done, so going right is still best but capped.
    reward = lambda z: z[..., 0]  # noqa: E731
    done = lambda z: z[..., 0] > 0.15  # noqa: E731
    kw = dict(action_dim=A, horizon=4, num_candidates=300, num_elites=30, iterations=6, seed=0)
    free = LatentCEM(LinearDynamics(), reward, **kw).plan(torch.zeros(1, D))
    masked = LatentCEM(LinearDynamics(), reward, done_fn=done, **kw).plan(torch.zeros(1, D))
    assert free[0, :, 0].min() > 0.8  # unmasked: push right on every step
    # masked: total reward is capped once done; later steps stop mattering, so they are not
    # all pinned to +1 as in the unmasked plan
    assert masked[0, :, 0].min() < 0.8


def test_policy_interface_warm_start_reset_and_repeat() -> None:
    model = linear_world_model()
    cem = LatentCEM(model, quadratic_reward(GOAL), action_dim=A, horizon=3, num_candidates=64,
                    num_elites=8, iterations=2, action_repeat=2, seed=0)
    td = TensorDict({"latent": torch.zeros(2, D)}, batch_size=[2])
    a1 = cem(td)["action"].clone()
    assert a1.shape == (2, A) and a1.abs().max() <= 1.0
    assert cem._prev_plan is not None
    a2 = cem(td)["action"]
    assert torch.equal(a1, a2)  # held for action_repeat = 2 calls
    cem.reset()
    assert cem._prev_plan is None
    one = TensorDict({"latent": torch.zeros(D)}, batch_size=[])
    assert cem(one)["action"].shape == (A,)
    cem.reset(torch.tensor([0]))  # partial reset keeps the other rows' warm start


def test_pixels_in_key_encodes_first() -> None:
    model = WorldModel(latent_dim=8, image_size=16, channels=4, dynamics_hidden=[16]).eval()
    cem = LatentCEM(model, lambda z: -z.pow(2).sum(-1), horizon=2, num_candidates=16,
                    num_elites=4, iterations=1, in_key="pixels")
    td = TensorDict({"pixels": torch.randint(0, 255, (3, 16, 16, 3), dtype=torch.uint8)}, [3])
    assert cem(td)["action"].shape == (3, 4)
    with pytest.raises(ValueError, match="in_key"):
        LatentCEM(model, lambda z: z.sum(-1), in_key="state")


def test_bad_arguments_are_named() -> None:
    m = LinearDynamics()
    with pytest.raises(ValueError, match="num_elites"):
        LatentCEM(m, lambda z: z.sum(-1), num_candidates=10, num_elites=20)
    with pytest.raises(ValueError, match="reward_on"):
        LatentCEM(m, lambda z: z.sum(-1), reward_on="sum")
    with pytest.raises(ValueError, match="matmul_dtype"):
        LatentCEM(m, lambda z: z.sum(-1), matmul_dtype="bfloat16")  # no fused path


def test_per_dimension_action_bounds_hold_every_planned_action() -> None:
    """planner.action_high=[1, 1, 1, -0.9]: a dimension can be pinned (the gripper kept
    open) even where the reward would pull it elsewhere; the random planner obeys too."""
    high = [1.0, 1.0, 1.0, -0.9]
    cem = LatentCEM(linear_world_model(), quadratic_reward(GAIN * torch.ones(A)), action_dim=A,
                    horizon=3, num_candidates=200, num_elites=20, iterations=5,
                    action_high=OmegaConf.create(high), seed=0)
    plan = cem.plan(torch.zeros(2, D))
    assert plan[..., 3].max() <= -0.9 and plan[..., 3].min() >= -1.0
    assert plan[:, 0, :3].min() > 0.6  # the free dimensions still go to the optimum (1)
    rnd = RandomPlanner(action_dim=A, horizon=4, action_high=high, seed=0).plan(torch.zeros(50, D))
    assert rnd[..., 3].max() <= -0.9 and rnd[..., :3].max() > 0.9
    with pytest.raises(ValueError, match="action_high must be a number or 4 numbers"):
        LatentCEM(LinearDynamics(), lambda z: z.sum(-1), action_high=[1.0, 1.0])
    with pytest.raises(ValueError, match="every dimension"):
        RandomPlanner(action_low=[-1.0, -1.0, -1.0, 0.0], action_high=high)


def test_torchrl_cem_reference_finds_the_optimum() -> None:
    torch.manual_seed(0)
    ref = TorchRLCEM(linear_world_model(), quadratic_reward(GOAL), action_dim=A, horizon=3,
                     num_candidates=400, num_elites=40, iterations=8)
    td = ref(TensorDict({"latent": torch.zeros(2, D)}, batch_size=[2]))
    assert td["action"].shape == (2, A)
    assert torch.allclose(td["action"], OPT.expand(2, A), atol=0.12), td["action"]
    ref.reward_fn = quadratic_reward(torch.zeros(D))  # the stage changed: optimum is a = 0
    a = ref.act(torch.zeros(1, D))
    assert a.abs().max() < 0.12


def test_random_planner_is_bounded_and_seeded() -> None:
    a = RandomPlanner(action_dim=A, horizon=5, seed=3).plan(torch.zeros(7, D))
    b = RandomPlanner(action_dim=A, horizon=5, seed=3).plan(torch.zeros(7, D))
    assert a.shape == (7, 5, A) and torch.equal(a, b)
    assert a.min() >= -1 and a.max() <= 1 and a.std() > 0.3


@pytest.mark.parametrize("name,cls", [("cem", LatentCEM), ("torchrl_cem", TorchRLCEM),
                                      ("random", RandomPlanner)])
def test_hydra_configs_instantiate_partially(name: str, cls: type) -> None:
    cfg = OmegaConf.create({"seed": 0, "planner": OmegaConf.load(CONF / f"{name}.yaml"),
                            "search": {"horizon": 3, "num_candidates": 32, "num_elites": 4,
                                       "iterations": 2}})  # the sizes the presets set
    cfg.planner.num_candidates = 32 if "num_candidates" in cfg.planner else None
    if cfg.planner.num_candidates is None:
        del cfg.planner["num_candidates"]
    else:
        cfg.planner.num_elites = 4
    planner = instantiate(cfg.planner)(model=linear_world_model(), reward_fn=quadratic_reward(GOAL))
    assert isinstance(planner, cls)
    td = planner(TensorDict({"latent": torch.zeros(2, D)}, batch_size=[2]))
    assert td["action"].shape == (2, A)


def test_cem_drives_a_transformed_env_rollout() -> None:
    from torchrl.data import Bounded, Composite, Unbounded
    from torchrl.envs import EnvBase, TransformedEnv

    from avid_rl.world_model import LatentEncode

    class Pixels(EnvBase):
        def __init__(self) -> None:
            super().__init__(batch_size=torch.Size([]))
            self.observation_spec = Composite(
                pixels=Bounded(0, 255, (16, 16, 3), dtype=torch.uint8))
            self.action_spec = Bounded(-1.0, 1.0, (4,))
            self.reward_spec = Unbounded((1,))

        def _reset(self, td=None):
            return TensorDict({"pixels": torch.zeros(16, 16, 3, dtype=torch.uint8),
                               "done": torch.zeros(1, dtype=torch.bool),
                               "terminated": torch.zeros(1, dtype=torch.bool)}, [])

        def _step(self, td):
            px = (td["action"][:3].add(1).mul(100)).to(torch.uint8).expand(16, 16, 3).clone()
            return TensorDict({"pixels": px, "reward": torch.zeros(1),
                               "done": torch.zeros(1, dtype=torch.bool),
                               "terminated": torch.zeros(1, dtype=torch.bool)}, [])

        def _set_seed(self, seed):
            return seed

    model = WorldModel(latent_dim=8, image_size=16, channels=4, dynamics_hidden=[16]).eval()
    env = TransformedEnv(Pixels(), LatentEncode(model))
    cem = LatentCEM(model, lambda z: -z.pow(2).sum(-1), horizon=3, num_candidates=32,
                    num_elites=4, iterations=2, seed=0)
    roll = env.rollout(3, policy=cem)
    assert roll["action"].shape == (3, 4) and roll["latent"].shape == (3, 8)
    assert roll["action"].abs().max() <= 1.0


def test_action_cost_holds_still_where_the_reward_is_flat() -> None:
    """planner.action_cost: on a plateau (every latent within 1 of the goal scores the same,
    as log C does at a goal) the plain CEM's plan wanders; with the cost it stays put."""
    def plateau(z: torch.Tensor) -> torch.Tensor:
        return -((z.norm(dim=-1) - 1.0).clamp_min(0.0))

    moves = {}
    for cost in (0.0, 1.0):
        cem = LatentCEM(linear_world_model(), plateau, action_dim=A, horizon=3,
                        num_candidates=300, num_elites=30, iterations=6, init_std=1.0,
                        seed=0, action_cost=cost)
        moves[cost] = float(cem.plan(torch.zeros(1, D))[0].abs().max())
    assert moves[1.0] < 0.1 < moves[0.0], moves
    with pytest.raises(ValueError, match="action_cost"):
        LatentCEM(linear_world_model(), plateau, action_dim=A, action_cost=-1.0)


def test_grip_hold_keeps_the_grip_until_the_plan_clearly_asks_for_the_other() -> None:
    """planner.grip_hold: the env closes the fingers where the grip command is > 0, and a
    CEM mean over elites that disagree sits near 0; with the hold, a command of the other
    sign weaker than the hold keeps the last one, so a grasped cup is not let go by noise.
    A new trial (reseed) forgets the last command."""
    planned = [0.8, -0.2, -0.3, -0.7, 0.1, 0.6]

    def executed(hold: float) -> list[float]:
        cem = LatentCEM(linear_world_model(), lambda z: -z.norm(dim=-1), action_dim=A,
                        horizon=2, num_candidates=8, num_elites=2, iterations=1, seed=0,
                        grip_hold=hold)
        script = iter(planned)
        cem.plan = lambda latent: torch.full((1, 2, A), next(script))
        return [round(float(cem.act(torch.zeros(1, D))[0, -1]), 3) for _ in planned]

    assert executed(0.0) == planned
    assert executed(0.5) == [0.8, 0.8, 0.8, -0.7, -0.7, 0.6]
    cem = LatentCEM(linear_world_model(), lambda z: -z.norm(dim=-1), action_dim=A, seed=0,
                    horizon=2, num_candidates=8, num_elites=2, iterations=1, grip_hold=0.5)
    grips = iter([0.8, -0.2])
    cem.plan = lambda latent: torch.full((1, 2, A), next(grips))
    cem.act(torch.zeros(1, D))
    cem.reseed(1)
    assert float(cem.act(torch.zeros(1, D))[0, -1]) == pytest.approx(-0.2)
    for bad, match in ((1.5, "grip_hold"), (True, "grip_hold"), ("tight", "got 'tight'")):
        with pytest.raises(ValueError, match=match):
            LatentCEM(linear_world_model(), lambda z: z.sum(-1), action_dim=A, grip_hold=bad)
    with pytest.raises(ValueError, match="grip_dim=7"):
        LatentCEM(linear_world_model(), lambda z: z.sum(-1), action_dim=A, grip_dim=7)


def test_uncertainty_cost_steers_the_plan_away_from_what_the_model_is_unsure_of() -> None:
    """planner.uncertainty_cost: the reward favours a[0] > 0 a little, but there the model's
    dynamics std is large; with the cost the plan takes a[0] < 0, where it is sure."""
    model = linear_world_model()
    lin = model.dynamics_net.std_net[0]
    with torch.no_grad():
        lin.weight.zero_()
        lin.weight[:, D] = 5.0  # std rises with the first action dimension
        lin.bias.zero_()
    first = {}
    for cost in (0.0, 1.0):
        cem = LatentCEM(model, lambda z: z[..., 0], action_dim=A, horizon=3, num_candidates=200,
                        num_elites=20, iterations=5, seed=0, uncertainty_cost=cost)
        first[cost] = float(cem.plan(torch.zeros(1, D))[0, 0, 0])
    assert first[0.0] > 0.5 and first[1.0] < -0.5, first
    for bad in (-1.0, True, "high"):
        with pytest.raises(ValueError, match="uncertainty_cost"):
            LatentCEM(model, lambda z: z.sum(-1), action_dim=A, uncertainty_cost=bad)
    with pytest.raises(ValueError, match="needs a model with dynamics"):
        LatentCEM(LinearDynamics(), lambda z: z.sum(-1), action_dim=A, uncertainty_cost=1.0)


@pytest.mark.parametrize("fused", [True, False])
def test_ensemble_pessimism_steers_the_plan_to_where_the_members_agree(fused: bool) -> None:
    """planner.ensemble_pessimism: the model's own head says a[0] raises the reward, its
    ensemble member says it lowers it; on the own head alone the plan takes a[0] > 0, with
    the members' mean - std it leaves a[0] near 0, where they agree."""
    model = linear_world_model()
    member = WorldModel(latent_dim=D, action_dim=A, image_size=16, channels=4,
                        dynamics_hidden=[], ensemble=1).eval()
    member.load_state_dict(model.state_dict(), strict=False)
    with torch.no_grad():
        lin = member.dynamics_members[0][0]
        lin.weight.copy_(member.dynamics_net.mean_net[0].weight)
        lin.bias.zero_()
        lin.weight[0, D] = -GAIN  # member 1: a[0] moves z[0] the other way
    first = {}
    for beta in (None, 1.0):
        cem = LatentCEM(member, lambda z: z[..., 0] + 0.1 * z[..., 1], action_dim=A, horizon=3,
                        num_candidates=200, num_elites=20, iterations=5, seed=0, fused=fused,
                        ensemble_pessimism=beta)
        first[beta] = cem.plan(torch.zeros(1, D))[0, 0]
    assert float(first[None][0]) > 0.5 and abs(float(first[1.0][0])) < 0.3, first
    assert float(first[1.0][1]) > 0.5  # where the members agree, the reward still steers
    for bad in (-1.0, True, "high"):
        with pytest.raises(ValueError, match="ensemble_pessimism must be"):
            LatentCEM(member, lambda z: z.sum(-1), action_dim=A, ensemble_pessimism=bad)
    with pytest.raises(ValueError, match="needs a world model with an ensemble"):
        LatentCEM(model, lambda z: z.sum(-1), action_dim=A, ensemble_pessimism=0.0)


def test_reward_exp_scores_the_sum_of_C_not_of_log_C() -> None:
    """planner.reward_exp: two candidates whose log C are (-10, -10) and (0, -30): the
    paper's sum of log C ranks the first higher, the sum of C the second, which reaches
    the goal on one step."""
    latents = torch.tensor([[[[-10.0], [-10.0]], [[0.0], [-30.0]]]])  # [B=1, N=2, L=2, D=1]
    for exp, best in ((False, 0), (True, 1)):
        cem = LatentCEM(linear_world_model(), lambda z: z[..., 0], action_dim=A,
                        reward_exp=exp)
        assert int(cem._returns(latents).argmax(-1)) == best
    with pytest.raises(ValueError, match="reward_exp must be true or false"):
        LatentCEM(linear_world_model(), lambda z: z[..., 0], action_dim=A, reward_exp="yes")


def test_grip_hold_start_fingers_keeps_a_cup_in_the_gripper_shut() -> None:
    """planner.grip_hold_start=fingers: a trial that starts with the fingers shut (a cup in
    the gripper) holds them shut against a first plan that asks weakly to open; the
    default takes the first plan's sign, and a reading after the first command is ignored."""
    def first_grip(start: str, shut: bool, second: bool = False) -> list[float]:
        cem = LatentCEM(linear_world_model(), lambda z: z.sum(-1), action_dim=A,
                        grip_hold=0.5, grip_hold_start=start)
        grips = iter([-0.3, 0.2])
        cem.plan = lambda latent: torch.full((1, 2, A), next(grips))
        cem.reseed(0)
        cem.observe_fingers(shut)
        out = [float(cem.act(torch.zeros(1, D))[0, -1])]
        if second:
            cem.observe_fingers(not shut)
            out.append(float(cem.act(torch.zeros(1, D))[0, -1]))
        return out

    assert first_grip("fingers", shut=True) == [1.0]
    assert first_grip("plan", shut=True) == [pytest.approx(-0.3)]
    assert first_grip("fingers", shut=False) == [pytest.approx(-0.3)]  # open stays open
    assert first_grip("fingers", shut=True, second=True) == [1.0, pytest.approx(0.2)]
    with pytest.raises(ValueError, match="grip_hold_start must be"):
        LatentCEM(linear_world_model(), lambda z: z.sum(-1), action_dim=A,
                  grip_hold_start="sensor")


def test_the_stage_policy_hands_the_planner_the_robots_finger_reading() -> None:
    """LatentStagePolicy.act passes the robot's own grip reading (shut above the closure a
    cup leaves, open below) to a planner that takes it, before planning."""
    from avid_rl.learning.evaluate import LatentStagePolicy

    class Recorder:
        def __init__(self) -> None:
            self.seen: list[bool] = []

        def observe_fingers(self, shut: bool) -> None:
            self.seen.append(shut)

        def plan(self, latent: torch.Tensor, reward_fn) -> torch.Tensor:
            return torch.zeros(A)

    planner = Recorder()
    policy = LatentStagePolicy(None, None, planner, A)
    for closure in (0.43, 0.0):  # closed on the cup; open
        policy.act(torch.zeros(16, 16, 3, dtype=torch.uint8),
                   {keys.LATENT: torch.zeros(D), "grip": torch.tensor([closure])}, 1)
    assert planner.seen == [True, False]


def test_colored_noise_has_unit_variance_and_the_asked_for_smoothness() -> None:
    """planner.noise_beta's sampler: every step has variance 1 whatever beta; beta 0 is
    white (no correlation between steps), beta 2 keeps a direction (lag-1 corr > 0.5)."""
    from avid_rl.planners.cem import colored_noise

    gen = torch.Generator().manual_seed(0)
    for H in (1, 5, 8):
        for beta in (0.0, 2.0):
            x = colored_noise((4000, H, 3), beta, gen)
            assert x.shape == (4000, H, 3) and x.dtype == torch.float32
            assert torch.allclose(x.var(0), torch.ones(H, 3), atol=0.1), (H, beta)
    white, smooth = (colored_noise((4000, 8, 3), b, gen) for b in (0.0, 2.0))
    lag1 = [float((x[:, 1:] * x[:, :-1]).mean()) for x in (white, smooth)]
    assert abs(lag1[0]) < 0.05 and lag1[1] > 0.5, lag1


def test_noise_beta_smooth_candidates_push_further_in_one_direction() -> None:
    """A goal the whole horizon must push towards (reward z[0] on the last step), one CEM
    iteration from few candidates: smooth noise (beta 2) finds plans that go about 1.5x as
    far as white noise over 20 seeds; a bad beta is refused."""
    far = {}
    for beta in (0.0, 2.0):
        far[beta] = sum(
            float(LatentCEM(linear_world_model(), lambda z: z[..., 0], action_dim=A, horizon=8,
                            num_candidates=32, num_elites=4, iterations=1, init_std=0.3,
                            reward_on="last", seed=seed, noise_beta=beta
                            ).plan(torch.zeros(1, D))[0, :, 0].sum())
            for seed in range(20)) / 20
    assert far[2.0] > 1.3 * far[0.0] > 0, far
    for bad in (-1.0, True, "pink", 6.0):
        with pytest.raises(ValueError, match="noise_beta must be"):
            LatentCEM(linear_world_model(), lambda z: z[..., 0], action_dim=A, noise_beta=bad)

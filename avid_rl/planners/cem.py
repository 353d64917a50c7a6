"""Latent-space MPC with the cross-entropy method (AVID §III-C, after SOLAR).

Everything is batched over (envs B) × (candidates N): one CEM iteration samples
``[B, N, H, A]`` action sequences, rolls the mean dynamics ``s_{t+1} = mu(s_t, a_t)`` out on
plain tensors (no ``env.rollout``, no TensorDicts in the loop), scores them with
``reward_fn`` and refits a diagonal Gaussian to the ``num_elites`` best.

Speed: for a :class:`~avid_rl.world_model.WorldModel` the dynamics mean-MLP is run by a
fused path: the action half of the first layer is applied to all H steps in one matmul,
and each step is ``addmm`` → ELU → ``addmm`` … written into preallocated buffers, over
``B·N`` rows at once. Other models fall back to ``model.transition``. ``compile=True``
wraps the rollout in ``torch.compile`` (off by default: compile time dominates short runs).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from avid_rl import keys
from avid_rl.planners.base import (
    DoneFn,
    LatentPlannerBase,
    RewardFn,
    action_bounds,
    check_cem_sizes,
)


def _relu_(x: torch.Tensor) -> torch.Tensor:
    return F.relu(x, inplace=True)


def _elu_(x: torch.Tensor) -> torch.Tensor:
    return F.elu(x, inplace=True)


def _silu_(x: torch.Tensor) -> torch.Tensor:
    return F.silu(x, inplace=True)


_INPLACE = {nn.ReLU: _relu_, nn.ELU: _elu_, nn.SiLU: _silu_}
_ONEDNN_ATTR = {nn.ReLU: "relu"}
_onednn_ok: bool | None = None


@functools.lru_cache(maxsize=16)
def _noise_spectrum(H: int, beta: float, device: str) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`colored_noise`'s per-frequency amplitudes (scaled to unit variance per step)
    and which bins are real only; they depend on the horizon and beta alone, so a planner
    computes them once, not at every CEM iteration."""
    freqs = torch.fft.rfftfreq(H, dtype=torch.float64, device=device)
    freqs[0] = freqs[1] if H > 1 else 1.0
    amplitude = freqs.pow(-beta / 2.0)
    real_only = torch.zeros_like(freqs, dtype=torch.bool)  # the zero and Nyquist bins
    real_only[0] = True
    real_only[-1] |= H % 2 == 0
    # with norm="ortho", a step's variance is (sum over real bins of w^2 + 2 x the others') / H
    power = torch.where(real_only, amplitude.square(), 2 * amplitude.square()).sum()
    return amplitude * (H / power).sqrt(), real_only


def colored_noise(shape: tuple[int, ...], beta: float, generator: torch.Generator,
                  dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Unit-variance Gaussian noise ``[..., H, A]`` whose time axis (H) has a power
    spectrum ~ 1/f^beta: 0 is white, 2 a random walk's (iCEM, Pinneri et al. 2020).

    Drawn in the frequency domain with a random phase per frequency, so every step has the
    same variance. The zero frequency takes the lowest nonzero one's weight, so a
    sequence's mean does not swamp its shape; a horizon of 1 or 2 stays white."""
    *lead, H, A = shape
    device = generator.device
    amplitude, real_only = _noise_spectrum(H, float(beta), str(device))
    draw = dict(generator=generator, dtype=torch.float64, device=device)
    re = torch.randn((*lead, A, amplitude.numel()), **draw)
    im = torch.randn((*lead, A, amplitude.numel()), **draw)
    spectrum = torch.where(real_only, torch.complex(re, torch.zeros_like(im)),
                           torch.complex(re, im) / 2 ** 0.5) * amplitude
    noise = torch.fft.irfft(spectrum, n=H, norm="ortho")
    return noise.transpose(-1, -2).to(dtype).contiguous()


def _onednn_linear_available() -> bool:
    """Whether oneDNN's fused linear+activation op (used by inductor) works here, in bf16."""
    global _onednn_ok
    if _onednn_ok is None:
        try:
            x = torch.ones(2, 3, dtype=torch.bfloat16)
            w = torch.ones(4, 3, dtype=torch.bfloat16)
            y = torch.ops.mkldnn._linear_pointwise(x, w, torch.zeros(4, dtype=torch.bfloat16),
                                                   "relu", [], "")
            _onednn_ok = bool(torch.allclose(y.float(), torch.full((2, 4), 3.0)))
        except (RuntimeError, AttributeError, NotImplementedError):
            _onednn_ok = False
    return _onednn_ok


def _fusable_mlp(model: nn.Module) -> tuple[list[nn.Linear], list[nn.Module], bool] | None:
    """(Linear layers, activation modules, residual) of a WorldModel's mean MLP, or None."""
    dyn = getattr(model, "dynamics_net", None)
    net = getattr(dyn, "mean_net", None)
    if not isinstance(net, nn.Sequential) or len(net) % 2 != 1:
        return None
    linears, acts = list(net[0::2]), list(net[1::2])
    if not all(isinstance(m, nn.Linear) for m in linears):
        return None
    if not all(type(m) in _INPLACE for m in acts):
        return None
    if any(isinstance(m, nn.ELU) and m.alpha != 1.0 for m in acts):
        return None
    return linears, acts, bool(dyn.residual)


class LatentCEM(LatentPlannerBase):
    """CEM planner over the world model's latent dynamics; a TorchRL policy.

    Args:
        model: world model with ``transition(latent, action) -> next latent`` (and
            ``encode`` when ``in_key="pixels"``).
        reward_fn: ``latents [..., D] -> rewards [...]``, e.g.
            ``lambda z: classifiers.log_prob(z, stage)``; settable attribute.
        horizon: planned decision steps H; each is held for ``action_repeat`` model steps.
        num_candidates, num_elites, iterations: CEM sizes.
        init_std, min_std: sampling std at the start of a plan, and its floor.
        warm_start: start from the previous plan shifted by one decision step.
        reward_on: ``"all"`` sums rewards of every predicted step; ``"last"`` scores only
            the final predicted latent (or the one at the first predicted done).
        action_repeat: the policy replans every ``action_repeat`` calls and repeats the
            first planned action in between (the model still steps once per env step).
        done_fn: optional ``latents [..., D] -> bool [...]``; rewards after the first
            predicted done are masked (the done step's own reward is kept).
        keep_mean: candidate 0 is the current mean (never lose the incumbent).
        action_low, action_high: box bounds, samples are clamped to them: numbers, or one
            number per action dimension.
        fused: run a WorldModel's mean MLP through the fused, preallocated path.
        matmul_dtype: ``"float32"`` (exact), ``"bfloat16"`` (dynamics MLP in bf16; several
            times faster on CPUs with AMX / avx512_bf16 and on GPUs, latents kept float32)
            or ``"auto"`` (bf16 where the hardware supports it).
        compile: wrap the rollout in ``torch.compile``.
        seed: seeds the planner's own generator (reproducible plans).
        action_cost: subtracted from each candidate's score times its actions' squared sum
            (over the horizon and the action dimensions): where the reward is flat, as
            ``log C`` is at a goal, the plan that holds still wins (0 = none).
        grip_hold: hysteresis on the binary grip command (action dimension ``grip_dim``,
            the env closes the fingers where it is > 0): the executed command keeps the
            sign of the last one unless the plan asks for the other with at least this
            magnitude. The plan is a mean over elites, so where they disagree about the
            grip it sits near 0 and its sign flips from step to step, which opens fingers
            around a grasped cup (``docs/diagnose.md``). 0 = off: the plan's sign, as is.
            The last command is kept across MPC segments (a cup held at the end of stage 1
            stays held into stage 2) and forgotten at ``reseed``, each evaluation trial's
            start; Algorithm 1's attempts do not reseed, so there it carries over.
        grip_hold_start: where ``grip_hold``'s hysteresis starts a trial: ``"plan"`` (the
            first plan's sign, as is) or ``"fingers"`` (the fingers' own state, passed in by
            :meth:`observe_fingers`: a trial that starts with the cup in the gripper keeps
            it shut until the plan asks to open with at least ``grip_hold``).
        grip_dim: which action dimension is the grip (default: the last).
        uncertainty_cost: subtracted from each candidate's score times the sum over its
            imagined steps of the mean log std of the model's ``dynamics`` (its p(s'|s, a)),
            so plans that lean on what the model is unsure of pay for it: a guard against
            the search exploiting the model's errors (``docs/diagnose.md``; 0 = none; needs
            a model with ``dynamics(latent, action) -> (mean, std)``).
        ensemble_pessimism: ``None`` (default) rolls the candidates out under the model's
            own mean dynamics. A number β >= 0 rolls every candidate out under each of the
            model's ``num_members`` mean-dynamics heads (``WorldModel(ensemble=K)``: K + 1
            heads, K + 1 times the rollouts) and scores it by the members' mean return minus
            β times their std: a plan the heads disagree about, one that leans on where
            the data left the model open, pays for it (PETS-style; ``docs/diagnose.md``).
        reward_exp: score a candidate by the sum of ``exp(reward)`` over its steps, for a
            ``log C`` reward the sum of C itself, instead of the sum of the rewards (the
            paper's log C). Far from the goal log C tells 0.001 from 0.01 as loudly as 0.1
            from 1, so the classifier's guesses on what it never saw steer the plan; C
            leaves them near 0 (``docs/diagnose.md``). False = the paper's.
        noise_beta: the exponent of the candidates' noise spectrum over the horizon,
            ~ 1/f^beta (:func:`colored_noise`): 0 draws each step's noise independently
            (the paper's CEM), 2-3 draws smooth sequences that keep a direction for several
            steps, as iCEM does for manipulation (Pinneri et al. 2020; ``docs/diagnose.md``).
    """

    def __init__(self, model: nn.Module, reward_fn: RewardFn, action_dim: int = 4,
                 horizon: int = 10, num_candidates: int = 1000, num_elites: int = 100,
                 iterations: int = 5, init_std: float = 1.0, min_std: float = 0.05,
                 warm_start: bool = True, reward_on: str = "all", action_repeat: int = 1,
                 done_fn: DoneFn | None = None, keep_mean: bool = True,
                 action_low: float | Sequence[float] = -1.0,
                 action_high: float | Sequence[float] = 1.0, in_key: str = keys.LATENT,
                 out_key: str = keys.ACTION, fused: bool = True, matmul_dtype: str = "float32",
                 compile: bool = False, seed: int | None = None,
                 action_cost: float = 0.0, grip_hold: float = 0.0,
                 grip_dim: int = -1, uncertainty_cost: float = 0.0,
                 ensemble_pessimism: float | None = None, reward_exp: bool = False,
                 grip_hold_start: str = "plan", noise_beta: float = 0.0) -> None:
        super().__init__(model, action_dim, in_key, out_key)
        if (isinstance(noise_beta, bool) or not isinstance(noise_beta, (int, float))
                or not 0.0 <= noise_beta <= 5.0):
            raise ValueError(f"noise_beta must be a number in [0, 5] (the candidates' noise "
                             f"spectrum ~ 1/f^beta over the horizon; 0 = white, the paper's), "
                             f"got {noise_beta!r}")
        self.noise_beta = float(noise_beta)
        if action_cost < 0:
            raise ValueError(f"action_cost must be >= 0, got {action_cost}")
        self.action_cost = float(action_cost)
        if (isinstance(uncertainty_cost, bool) or not isinstance(uncertainty_cost, (int, float))
                or not uncertainty_cost >= 0):
            raise ValueError(f"uncertainty_cost must be a number >= 0 (0 = none), got "
                             f"{uncertainty_cost!r}")
        if uncertainty_cost and not callable(getattr(model, "dynamics", None)):
            raise ValueError("uncertainty_cost needs a model with dynamics(latent, action) -> "
                             "(mean, std)")
        self.uncertainty_cost = float(uncertainty_cost)
        if ensemble_pessimism is not None:
            if (isinstance(ensemble_pessimism, bool)
                    or not isinstance(ensemble_pessimism, (int, float))
                    or not ensemble_pessimism >= 0):
                raise ValueError(f"ensemble_pessimism must be null (the model's own dynamics) "
                                 f"or a number >= 0, got {ensemble_pessimism!r}")
            if int(getattr(model, "num_members", 1)) < 2:
                raise ValueError("ensemble_pessimism needs a world model with an ensemble of "
                                 "mean dynamics (world_model.build.ensemble >= 1)")
            ensemble_pessimism = float(ensemble_pessimism)
        self.ensemble_pessimism = ensemble_pessimism
        if not isinstance(reward_exp, bool):
            raise ValueError(f"reward_exp must be true or false, got {reward_exp!r}")
        self.reward_exp = reward_exp
        if (isinstance(grip_hold, bool) or not isinstance(grip_hold, (int, float))
                or not 0.0 <= grip_hold <= 1.0):
            raise ValueError(f"grip_hold must be in [0, 1] (the plan's grip command that "
                             f"overrides the last one's sign; 0 = off), got {grip_hold!r}")
        if not -action_dim <= int(grip_dim) < action_dim:
            raise ValueError(f"grip_dim={grip_dim} is not an action dimension of "
                             f"{action_dim}")
        self.grip_hold, self.grip_dim = float(grip_hold), int(grip_dim) % action_dim
        if grip_hold_start not in ("plan", "fingers"):
            raise ValueError(f"grip_hold_start must be 'plan' or 'fingers', got "
                             f"{grip_hold_start!r}")
        self.grip_hold_start = grip_hold_start
        self._last_grip: torch.Tensor | None = None  # [B], the last executed grip command
        check_cem_sizes(horizon, num_candidates, num_elites, iterations, action_repeat,
                        reward_on)
        self.action_low, self.action_high = action_bounds(action_low, action_high, action_dim)
        if min_std < 0 or init_std <= 0:
            raise ValueError(f"need init_std > 0 and min_std >= 0, got {init_std}, {min_std}")
        self.reward_fn, self.done_fn = reward_fn, done_fn
        self.horizon, self.num_candidates, self.num_elites = int(horizon), int(num_candidates), int(
            num_elites)
        self.iterations, self.action_repeat = int(iterations), int(action_repeat)
        self.init_std, self.min_std = float(init_std), float(min_std)
        self.warm_start, self.reward_on, self.keep_mean = bool(warm_start), reward_on, keep_mean
        if matmul_dtype not in ("float32", "bfloat16", "auto"):
            raise ValueError("matmul_dtype must be float32, bfloat16 or auto, "
                             f"got {matmul_dtype!r}")
        self.fused = fused and _fusable_mlp(model) is not None
        if matmul_dtype != "float32" and not self.fused:
            raise ValueError(f"matmul_dtype={matmul_dtype!r} needs the fused path (a WorldModel "
                             "with a Linear/activation dynamics MLP and fused=True)")
        self.matmul_dtype = matmul_dtype
        self.generator = torch.Generator()
        self.seed = None if seed is None else int(seed)
        if seed is not None:
            self.generator.manual_seed(int(seed))
        self._rollout_fn = torch.compile(self._rollout, dynamic=False) if compile else self._rollout
        self._bufs: dict[str, torch.Tensor] = {}
        self._prev_plan: torch.Tensor | None = None  # [B, H, A]
        self._cached_action: torch.Tensor | None = None
        self._calls = 0
        self.last_plan: torch.Tensor | None = None

    # ----------------------------------------------------------------------------- state
    def reset(self, env_ids: torch.Tensor | None = None) -> None:
        """Clear the warm start (all envs, or the ``env_ids`` rows) and the repeat counter."""
        if env_ids is None or self._prev_plan is None:
            self._prev_plan = None
            self._cached_action = None
            self._calls = 0
            return
        self._prev_plan[env_ids] = 0.0
        self._calls = 0  # replan at the next call so reset envs get a fresh action

    def _buf(self, name: str, shape: tuple[int, ...], like: torch.Tensor) -> torch.Tensor:
        b = self._bufs.get(name)
        if b is None or tuple(b.shape) != shape or b.dtype != like.dtype or b.device != like.device:
            b = torch.empty(shape, dtype=like.dtype, device=like.device)
            self._bufs[name] = b
        return b

    # --------------------------------------------------------------------------- rollout
    def _matmul_dtype(self, like: torch.Tensor) -> torch.dtype:
        if self.matmul_dtype == "float32":
            return like.dtype
        if self.matmul_dtype == "bfloat16":
            return torch.bfloat16
        if like.device.type == "cuda":  # auto
            return torch.bfloat16 if torch.cuda.is_bf16_supported() else like.dtype
        return torch.bfloat16 if torch.ops.mkldnn._is_mkldnn_bf16_supported() else like.dtype

    def _weights(self, dtype: torch.dtype, member: int = 0
                 ) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Transposed (weight, bias) of the mean MLP (of ensemble ``member``) in the matmul
        dtype, once per plan."""
        linears = (_fusable_mlp(self.model)[0] if member == 0
                   else list(self.model.mean_net(member)[0::2]))
        return [(lin.weight.t().to(dtype), lin.bias.to(dtype)) for lin in linears]


    def _rollout(self, z0: torch.Tensor, actions: torch.Tensor, out: torch.Tensor,
                 wts: list[tuple[torch.Tensor, torch.Tensor]] | None = None,
                 member: int = 0) -> torch.Tensor:
        """Mean-dynamics rollout. ``z0 [M, D]``, ``actions [M, H, A]`` -> ``out [L, M, D]``.

        The fused path splits layer 1 into its latent and action halves (two ``addmm``s
        reading ``z_t`` and the strided ``a_t`` in place, so nothing is concatenated or
        copied) and writes every layer with ``addmm(out=...)`` + an in-place activation into
        preallocated buffers; ``z_{t+1}`` is written straight into ``out[t]``. With a
        bfloat16 matmul dtype the latents themselves stay float32 (only the MLP runs in bf16),
        so residual steps do not accumulate bf16 rounding. ``member`` picks the ensemble's
        head (0: the model's own; the fused path takes its weights in ``wts``).
        """
        r = self.action_repeat
        L = out.shape[0]
        if not self.fused:
            z = z0
            for t in range(L):
                z = (self.model.transition(z, actions[:, t // r], member) if member
                     else self.model.transition(z, actions[:, t // r]))
                out[t] = z
            return out
        _, act_mods, residual = _fusable_mlp(self.model)
        acts = [_INPLACE[type(m)] for m in act_mods]
        if wts is None:
            wts = self._weights(z0.dtype, member)
        mm_dtype = wts[0][0].dtype
        if (mm_dtype == torch.bfloat16 and z0.device.type == "cpu"
                and all(type(m) in _ONEDNN_ATTR for m in act_mods) and _onednn_linear_available()):
            return self._rollout_onednn(z0, actions, out, wts, act_mods, residual)
        M, D = z0.shape
        same = mm_dtype == z0.dtype
        if not same:
            actions = actions.to(mm_dtype)
        hbufs = [self._buf(f"h{i}", (M, w.shape[1]), w) for i, (w, _) in enumerate(wts)]
        zin = None if same else self._buf("zin", (M, D), wts[0][0])
        (w1, b1), rest = wts[0], wts[1:]
        w1z, w1a = w1[:D], w1[D:]
        z = z0
        for t in range(L):
            if zin is not None:
                zin.copy_(z)
            h = torch.addmm(b1, actions[:, t // r], w1a, out=hbufs[0])
            h.addmm_(z if zin is None else zin, w1z)
            if rest:
                h = acts[0](h)
            for i, (w_t, b) in enumerate(rest):
                target = out[t] if (i == len(rest) - 1 and same) else hbufs[i + 1]
                h = torch.addmm(b, h, w_t, out=target)
                if i < len(rest) - 1:
                    h = acts[i + 1](h)
            if h.data_ptr() != out[t].data_ptr():
                out[t].copy_(h)
            if residual:
                out[t].add_(z)
            z = out[t]
        return out

    def _rollout_onednn(self, z0: torch.Tensor, actions: torch.Tensor, out: torch.Tensor,
                        wts: list[tuple[torch.Tensor, torch.Tensor]], act_mods: list[nn.Module],
                        residual: bool) -> torch.Tensor:
        """bf16 CPU rollout with oneDNN's fused linear+ReLU (~25% faster than addmm + relu_)."""
        r, L = self.action_repeat, out.shape[0]
        M, D = z0.shape
        lin = torch.ops.mkldnn._linear_pointwise
        ws = [(w_t.t(), b) for w_t, b in wts]  # oneDNN wants [out, in]
        attrs = [_ONEDNN_ATTR[type(m)] for m in act_mods]
        x = self._buf("x", (M, D + actions.shape[-1]), ws[0][0])
        z = z0
        for t in range(L):
            x[:, D:].copy_(actions[:, t // r])
            x[:, :D].copy_(z)
            h = x
            for (w, b), attr in zip(ws[:-1], attrs, strict=True):
                h = lin(h, w, b, attr, [], "")
            w, b = ws[-1]
            delta = lin(h, w, b, "none", [], "")
            if residual:
                torch.add(z, delta, out=out[t])
            else:
                out[t].copy_(delta)
            z = out[t]
        return out

    def _returns(self, latents: torch.Tensor) -> torch.Tensor:
        """``latents [B, N, L, D]`` -> scores ``[B, N]`` (masked after a predicted done)."""
        if self.reward_on == "last" and self.done_fn is None:
            return self._reward(latents[:, :, -1])
        reward = self._reward(latents)  # [B, N, L]
        if reward.shape != latents.shape[:-1]:
            raise ValueError(f"reward_fn must map [..., D] to [...]: got {tuple(reward.shape)} "
                             f"for latents {tuple(latents.shape)}")
        if self.done_fn is None:
            return reward.sum(-1)
        done = self.done_fn(latents).to(torch.int64)
        if self.reward_on == "last":
            # score of the terminal latent: the first predicted done, else the last step
            any_done = done.any(-1)
            first = torch.where(any_done, done.argmax(-1), reward.shape[-1] - 1)
            return reward.gather(-1, first.unsqueeze(-1)).squeeze(-1)
        after = done.cumsum(-1) > done
        return reward.masked_fill(after, 0.0).sum(-1)

    def _reward(self, latents: torch.Tensor) -> torch.Tensor:
        reward = self.reward_fn(latents)
        return reward.exp() if self.reward_exp else reward

    # ----------------------------------------------------------------------------- plan
    @torch.no_grad()
    def plan(self, latent: torch.Tensor) -> torch.Tensor:
        """Optimised action sequences ``[B, H, A]`` (CEM means) from start latents ``[B, D]``."""
        if latent.ndim != 2:
            raise ValueError(f"plan expects latents [B, D], got shape {tuple(latent.shape)}")
        B, D = latent.shape
        H, N, K, A = self.horizon, self.num_candidates, self.num_elites, self.action_dim
        L = H * self.action_repeat
        mean = torch.zeros(B, H, A, dtype=latent.dtype, device=latent.device)
        if self.warm_start and self._prev_plan is not None and self._prev_plan.shape[0] == B:
            mean[:, :-1] = self._prev_plan[:, 1:]
        std = torch.full_like(mean, self.init_std)
        noise = self._buf("noise", (B, N, H, A), latent)
        actions = self._buf("actions", (B, N, H, A), latent)
        latents = self._buf("latents", (L, B * N, D), latent)
        z0 = latent.unsqueeze(1).expand(B, N, D).reshape(B * N, D)
        low, high = self.action_low.to(latent), self.action_high.to(latent)
        members = (range(self.model.num_members - 1, -1, -1)  # member 0 last: its latents
                   if self.ensemble_pessimism is not None else (0,))  # stay for the costs
        wts = ({k: self._weights(self._matmul_dtype(latent), k) for k in members}
               if self.fused else dict.fromkeys(members))
        if latent.device.type != "cpu" and self.generator.device != latent.device:
            seed = self.generator.initial_seed()
            self.generator = torch.Generator(latent.device).manual_seed(seed)
        for _ in range(self.iterations):
            if self.noise_beta:
                noise.copy_(colored_noise(noise.shape, self.noise_beta, self.generator))
            else:
                noise.normal_(generator=self.generator)
            torch.addcmul(mean.unsqueeze(1), std.unsqueeze(1), noise, out=actions)
            if self.keep_mean:
                actions[:, 0] = mean
            actions.clamp_(low, high)
            per_member = []
            for k in members:
                self._rollout_fn(z0, actions.view(B * N, H, A), latents, wts[k], k)
                per_member.append(self._returns(latents.view(L, B, N, D).permute(1, 2, 0, 3)))
            if len(per_member) == 1:
                scores = per_member[0]
            else:
                returns = torch.stack(per_member)  # [members, B, N]
                scores = returns.mean(0) - self.ensemble_pessimism * returns.std(0)
            if self.action_cost:
                scores = scores - self.action_cost * actions.square().sum((-1, -2))
            if self.uncertainty_cost:
                scores = scores - self.uncertainty_cost * self._log_std(
                    z0, actions.view(B * N, H, A), latents).view(B, N)
            elite_idx = scores.topk(K, dim=1).indices  # [B, K]
            elites = actions.gather(1, elite_idx[:, :, None, None].expand(B, K, H, A))
            mean = elites.mean(1)
            std = elites.std(1).clamp_(min=self.min_std)
        plan = mean.clamp(low, high)
        self._prev_plan = plan.clone()
        self.last_plan = plan
        return plan

    def _log_std(self, z0: torch.Tensor, actions: torch.Tensor, latents: torch.Tensor
                 ) -> torch.Tensor:
        """Per rollout ``[M]``: the sum over its steps of the mean log std of the model's
        p(s_{t+1} | s_t, a_t), at the imagined latents ``latents [L, M, D]`` from ``z0``."""
        L, M, D = latents.shape
        before = torch.cat([z0.unsqueeze(0), latents[:-1]])  # s_t of each step t
        taken = actions.repeat_interleave(self.action_repeat, 1).transpose(0, 1)  # [L, M, A]
        _, std = self.model.dynamics(before.reshape(L * M, D),
                                     taken.reshape(L * M, -1).to(before))
        return std.log().mean(-1).view(L, M).sum(0)

    def act(self, latent: torch.Tensor) -> torch.Tensor:
        """First action of a fresh plan, or the held action between replans (action repeat)."""
        replan = (self._calls % self.action_repeat == 0 or self._cached_action is None
                  or self._cached_action.shape[0] != latent.shape[0])
        if replan:
            self._cached_action = self._held(self.plan(latent)[:, 0].clone())
            self._calls = 0
        self._calls += 1
        return self._cached_action.clone()

    def _held(self, action: torch.Tensor) -> torch.Tensor:
        """``action`` [B, A] with ``grip_hold``'s hysteresis on the grip command."""
        if not self.grip_hold:
            return action
        grip = action[:, self.grip_dim]
        last = self._last_grip
        if last is not None and last.shape == grip.shape:
            flips = ((grip > 0) != (last > 0)) & (grip.abs() < self.grip_hold)
            grip[flips] = last[flips]
        self._last_grip = grip.clone()
        return action

    def observe_fingers(self, shut: bool) -> None:
        """The robot's own finger reading before an action: with ``grip_hold`` and
        ``grip_hold_start="fingers"``, a trial's first command is held against it as if
        it were the last one (shut: +1, open: -1)."""
        if self.grip_hold and self.grip_hold_start == "fingers" and self._last_grip is None:
            self._last_grip = torch.tensor([1.0 if shut else -1.0])

    def reseed(self, seed: int) -> None:
        """A new trial: restart the generator and forget the last grip command."""
        super().reseed(seed)
        self._last_grip = None

    def flops_per_plan(self, batch: int = 1) -> float:
        """Matmul FLOPs of the dynamics rollouts of one ``plan`` (2·m·n·k per matmul)."""
        fusable = _fusable_mlp(self.model)
        if fusable is None:
            raise ValueError("flops_per_plan needs a WorldModel-style Linear/activation MLP")
        per_row = sum(2 * lin.in_features * lin.out_features for lin in fusable[0])
        rows = batch * self.num_candidates * self.horizon * self.action_repeat
        return float(per_row * rows * self.iterations)

"""Per-stage success classifiers C_0..C_S on world-model latents (AVID §III-C).

C_i's positives are the instruction images of stage i (plus goal images the robot reached
and a person confirmed); its negatives are "all other robot images": the background pool
(``set_background``), the other stages' positives, and explicit negatives added online (the
robot's false successes and EXPLORE frames). Stage 0 is the initial state, whose
"instruction images" are the demos' first frames. The loss is class-balanced (every
minibatch draws half positives, half negatives), so 10 positives against thousands of
negatives still train. ``log_prob`` is the planner's reward. Positives may carry soft
labels in (0, 1] (``add_positives(..., targets)``): the demo frames before a goal, labelled
by how far before it they are, teach ``log C_i`` a slope towards the goal.

The training sets are *images* (uint8 pixels), never latents: the world model is fine-tuned
online, and a latent stored under an old encoder would teach C_i to tell old-encoder
latents from new ones. :meth:`StageClassifiers.fit` encodes every stored image with the
encoder it is given, i.e. the current one, each time it runs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from avid_rl.images import random_shift

Encoder = Callable[[torch.Tensor], torch.Tensor]
"""uint8 pixels ``[B, H, W, 3]`` -> latents ``[B, D]`` (the current encoder's mean)."""


def encode_in_batches(encode: Encoder | None, images: torch.Tensor,
                      batch: int = 256) -> torch.Tensor:
    """``encode`` over ``images`` in batches, no grad; ``None`` means they are features."""
    if encode is None:
        return images.float()
    if images.shape[0] == 0:
        return torch.zeros(0, 0)
    with torch.no_grad():
        return torch.cat([encode(part).float() for part in images.split(batch)])


class QuadraticHead(nn.Module):
    """A goal-centred logit ``b - |A (x - c)|^2``: C is highest at a learned centre and falls
    off in every direction the metric ``A`` weighs, so ``log C`` is a (learned) squared
    distance to the goal wherever the planner looks, not an MLP's extrapolation that may rise
    again far from the data. ``fit`` starts ``c`` at the positives' mean."""

    def __init__(self, dim: int, rank: int) -> None:
        super().__init__()
        self.centre = nn.Parameter(torch.zeros(dim))
        self.metric = nn.Parameter(torch.eye(rank, dim) * (1.0 / dim) ** 0.5)
        self.bias = nn.Parameter(torch.full((1,), 4.0))  # C(centre) = 0.98: above any alpha

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        d = (x - self.centre) @ self.metric.T
        return (self.bias - (d * d).sum(-1)).unsqueeze(-1)


OTHER_POSITIVES = (True, False, "hard")
"""Which of the other stages' positives C_i takes as negatives (see StageClassifiers)."""

REWARDS = ("soft", "success", "both")
"""What the planner's reward ``log_prob`` reads with success heads (see StageClassifiers)."""


class StageClassifiers(nn.Module):
    """S+1 binary classifiers (small MLPs; ``hidden=()`` gives logistic heads;
    ``head="quadratic"`` gives :class:`QuadraticHead`) on latents.

    ``add_positives`` / ``add_negatives`` / ``set_background`` take images (any fixed
    per-item shape, normally uint8 ``[N, H, W, 3]``); ``fit(encode)`` turns them into latents
    with the encoder of the moment. Passing ``encode=None`` treats the stored items as
    features already (latents of an encoder that never changes, synthetic tests).
    """

    def __init__(self, num_stages: int, latent_dim: int, hidden: Sequence[int] = (64,),
                 lr: float = 1e-3, weight_decay: float = 1e-4, batch_size: int = 256,
                 steps: int = 500, noise_std: float = 0.0,
                 other_positives_as_negatives: bool | str = True, head: str = "mlp",
                 metric_rank: int | None = None, hard_negatives: int = 1,
                 labelled_negative_share: float = 0.0, success_heads: bool = False,
                 reward: str = "soft", unlabelled_prior: float | Sequence[float] = 0.0,
                 image_shift: int = 0, positive_copies: int = 1, seed: int = 0) -> None:
        super().__init__()
        if num_stages < 1 or latent_dim < 1:
            raise ValueError("need num_stages >= 1 and latent_dim >= 1, "
                             f"got {num_stages}, {latent_dim}")
        if head not in ("mlp", "quadratic"):
            raise ValueError(f"classifier head must be 'mlp' or 'quadratic', got {head!r}")
        if reward not in REWARDS:
            raise ValueError(f"classifier reward must be one of {REWARDS}, got {reward!r}")
        if reward != "soft" and not success_heads:
            raise ValueError(f"classifier reward={reward!r} reads the success heads: it needs "
                             "success_heads=true")
        if int(hard_negatives) < 1:
            raise ValueError(f"hard_negatives must be >= 1 (1 = uniform negatives), got "
                             f"{hard_negatives!r}")
        if not 0.0 <= float(labelled_negative_share) < 1.0:
            raise ValueError(f"labelled_negative_share must be in [0, 1), got "
                             f"{labelled_negative_share!r}")
        self.unlabelled_prior = _priors(unlabelled_prior, num_stages)
        # random shifts of every training image at each fit (DrQ's augmentation): ten
        # instruction images leave C_i a bump at each one's exact pixels, and the robot's
        # own goal frames, a few pixels off, fall beside them; each positive is drawn
        # positive_copies times, every other image once
        for name, value, low in (("image_shift", image_shift, 0),
                                 ("positive_copies", positive_copies, 1)):
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        if positive_copies > 1 and image_shift == 0:
            raise ValueError("positive_copies > 1 repeats the same latents unless "
                             "image_shift > 0: set image_shift, or positive_copies=1")
        self.image_shift, self.positive_copies = int(image_shift), int(positive_copies)
        if any(p > 0 for p in self.unlabelled_prior) and int(hard_negatives) > 1:
            raise ValueError("unlabelled_prior > 0 treats the background as unlabelled, and "
                             "hard-negative mining would draw its likeliest positives as "
                             "negatives: use hard_negatives=1 with it")
        # negatives per minibatch: draw hard_negatives times as many and keep the ones C
        # scores highest (online hard-negative mining); and this share of them from the
        # explicitly labelled negatives (false successes, EXPLORE "no"s) whenever there are
        # any, which a uniform draw over thousands of background frames would rarely pick
        self.hard_negatives = int(hard_negatives)
        self.labelled_negative_share = float(labelled_negative_share)
        self.head_kind, self.hidden = head, list(hidden)
        self.metric_rank = int(metric_rank or latent_dim)
        self.num_stages, self.latent_dim = int(num_stages), int(latent_dim)
        self.lr, self.weight_decay, self.batch_size = lr, weight_decay, int(batch_size)
        self.default_steps, self.noise_std = int(steps), float(noise_std)
        # the other stages' positives as C_i's negatives: all of them (True, the paper's
        # instruction images), none (False), or "hard": only those labelled 1, since the
        # soft approach frames of stage i+1 show stage i done (gripping the handle while
        # the drawer comes out) and would teach C_i that its own goal is not done
        if other_positives_as_negatives not in OTHER_POSITIVES:
            raise ValueError(f"other_positives_as_negatives must be one of {OTHER_POSITIVES}, "
                             f"got {other_positives_as_negatives!r}")
        self.other_positives_as_negatives = other_positives_as_negatives
        self.generator = torch.Generator().manual_seed(seed)
        # the heads' initial weights come from ``seed`` too, not from whatever the process
        # drew before (a run that trained its world model and one that loaded it from the
        # cache must get the same classifiers)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.heads = nn.ModuleList(self._head(self.hidden) for _ in range(num_stages + 1))
        # success_heads: a second head per stage, trained on the hard positives only, for
        # prob() (alpha tests, queries, evaluation stops); the first keeps every soft label
        # and gives log_prob() (the planner's reward). Soft approach labels give the reward
        # its slope but pull C below alpha at the goal itself (docs/diagnose.md).
        # reward: which heads log_prob() (the planner's reward) reads: "soft" the first (the
        # approach's slope), "success" the success heads, "both" the sum of their log C
        # (log of the product: the slope far away, and the success head's say at the goal,
        # where the soft head cannot tell the open fingers beside a handle from the grasp)
        self.reward = reward
        self.success: nn.ModuleList | None = None
        if success_heads:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed + 1)
                self.success = nn.ModuleList(self._head(self.hidden)
                                             for _ in range(num_stages + 1))
        # per-head input standardisation, set by fit() from that head's training set: the
        # latent scale is arbitrary (early in training the KL keeps it tiny)
        self.register_buffer("input_loc", torch.zeros(num_stages + 1, latent_dim))
        self.register_buffer("input_scale", torch.ones(num_stages + 1, latent_dim))
        self.positives: list[torch.Tensor | None] = [None] * (num_stages + 1)
        # each positive's target in (0, 1]: 1 for instruction and confirmed goal images,
        # below 1 for soft-labelled frames of the demo's approach (approach_targets)
        self.positive_targets: list[torch.Tensor | None] = [None] * (num_stages + 1)
        self.negatives: list[torch.Tensor | None] = [None] * (num_stages + 1)
        self.background: torch.Tensor | None = None

    def _head(self, hidden: list[int]) -> nn.Module:
        if self.head_kind == "quadratic":
            return QuadraticHead(self.latent_dim, self.metric_rank)
        layers: list[nn.Module] = []
        d = self.latent_dim
        for h in hidden:
            layers += [nn.Linear(d, h), nn.ReLU()]
            d = h
        layers.append(nn.Linear(d, 1))
        return nn.Sequential(*layers)

    # -------------------------------------------------------------------------- data
    def _check(self, stage: int) -> None:
        if not 0 <= int(stage) <= self.num_stages:
            raise ValueError(f"stage must be in 0..{self.num_stages}, got {stage}")

    def _item_shape(self) -> tuple[int, ...] | None:
        for t in (self.background, *self.positives, *self.negatives):
            if t is not None:
                return tuple(t.shape[1:])
        return None

    def _checked(self, images: torch.Tensor, what: str) -> torch.Tensor:
        images = torch.as_tensor(images).detach().cpu()
        if images.ndim < 2:
            raise ValueError(f"{what} must be a batch [N, ...] of images, got shape "
                             f"{tuple(images.shape)}")
        shape = self._item_shape()
        if shape is not None and tuple(images.shape[1:]) != shape:
            raise ValueError(f"{what} have item shape {tuple(images.shape[1:])} but the stored "
                             f"training images are {shape}")
        return images.clone()

    @staticmethod
    def _cat(stored: torch.Tensor | None, new: torch.Tensor) -> torch.Tensor:
        return new if stored is None else torch.cat([stored, new.to(stored.dtype)])

    def add_positives(self, stage: int, images: torch.Tensor,
                      targets: torch.Tensor | None = None) -> None:
        """Append positive images (instruction / confirmed goal images) for C_stage.

        ``targets`` (float ``[N]`` in (0, 1], default all 1) are soft labels: C_stage is
        trained towards them by cross-entropy, so log C of such a frame is taught log target.
        """
        self._check(stage)
        images = self._checked(images, "positives")
        if targets is None:
            targets = torch.ones(len(images))
        targets = torch.as_tensor(targets, dtype=torch.float32).detach().cpu().reshape(-1)
        if len(targets) != len(images):
            raise ValueError(f"got {len(targets)} targets for {len(images)} positives")
        if bool(((targets <= 0) | (targets > 1)).any()):
            raise ValueError("positive targets must be in (0, 1]")
        self.positives[stage] = self._cat(self.positives[stage], images)
        self.positive_targets[stage] = self._cat(self.positive_targets[stage], targets)

    def add_negatives(self, stage: int, images: torch.Tensor) -> None:
        """Append explicit negative images for C_stage (false successes, EXPLORE frames)."""
        self._check(stage)
        self.negatives[stage] = self._cat(self.negatives[stage],
                                          self._checked(images, "negatives"))

    def set_background(self, images: torch.Tensor) -> None:
        """Replace the pool of "all other robot images" (negatives for every stage)."""
        self.background = self._checked(images, "background images")

    def num_examples(self, stage: int) -> tuple[int, int]:
        """(positives, negatives) counts of C_stage's training set."""
        pos, neg = self.training_images(stage)
        return len(pos), len(neg)

    def training_images(self, stage: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(positive images, negative images) C_stage trains on."""
        self._check(stage)
        shape = self._item_shape() or (self.latent_dim,)
        empty = torch.zeros((0, *shape), dtype=torch.uint8)
        negs = [t for t in (self.background, self.negatives[stage]) if t is not None]
        negs += [p[self._as_negative(j)] for j, p in enumerate(self.positives)
                 if j != stage and p is not None]
        pos = self.positives[stage] if self.positives[stage] is not None else empty
        dtype = pos.dtype if len(pos) else (negs[0].dtype if negs else empty.dtype)
        neg = torch.cat([n.to(dtype) for n in negs]) if negs else empty.to(dtype)
        return pos.to(dtype), neg

    # ------------------------------------------------------------------------- model
    def logits(self, latent: torch.Tensor, stage: int) -> torch.Tensor:
        """Logit of C_stage for latents ``[..., D]`` -> ``[...]`` (the reward's head)."""
        return self._logits(latent, stage, self.heads)

    def _logits(self, latent: torch.Tensor, stage: int, heads: nn.ModuleList) -> torch.Tensor:
        self._check(stage)
        x = (latent - self.input_loc[stage]) / self.input_scale[stage]
        return heads[stage](x).squeeze(-1)

    def prob(self, latent: torch.Tensor, stage: int) -> torch.Tensor:
        """C_stage(latent) in (0, 1), shape ``[...]``: what alpha is tested against (the
        success head when there are separate ones)."""
        return torch.sigmoid(self._logits(latent, stage, self.success or self.heads))

    def log_prob(self, latent: torch.Tensor, stage: int) -> torch.Tensor:
        """log C_stage(latent) (numerically stable), shape ``[...]``: the planner's reward,
        from the heads ``reward`` names."""
        if self.reward == "soft" or self.success is None:
            return F.logsigmoid(self.logits(latent, stage))
        success = F.logsigmoid(self._logits(latent, stage, self.success))
        if self.reward == "success":
            return success
        return F.logsigmoid(self.logits(latent, stage)) + success

    def fit(self, encode: Encoder | None = None, steps: int | None = None,
            negatives_pool: torch.Tensor | None = None,
            stages: Sequence[int] | None = None, restart: bool = False,
            extra_latents: dict[int, tuple[torch.Tensor, torch.Tensor]] | None = None
            ) -> dict[int, float]:
        """Retrain C_0..C_S (or ``stages``) on the stored images encoded by ``encode`` now.

        ``extra_latents`` maps a stage to (positive, negative) latents ``[n, D]`` to train on
        beside the encoded images, e.g. the world model's imagined latents, which are what a
        planner scores (rung 2's ``diagnose.imagined_labels``); they are not stored.

        A classifier with no positives or no negatives is left untouched (and reported as
        ``nan``). ``negatives_pool`` (images) is a shortcut for ``set_background`` first.
        ``restart`` draws each fitted head afresh first, so its training steps do not add up
        over refits: fine-tuned refit after refit, a head fits the few instruction images
        ever more tightly and falls on the robot's own goal frames (docs/diagnose.md).
        """
        if negatives_pool is not None:
            self.set_background(negatives_pool)
        steps = self.default_steps if steps is None else int(steps)
        losses: dict[int, float] = {}
        device = next(self.parameters()).device
        cache: dict[int, torch.Tensor] = {}  # each stored tensor encoded once per fit

        def latents(images: torch.Tensor | None, copies: int = 1) -> list[torch.Tensor]:
            if images is None or len(images) == 0:
                return []
            if id(images) not in cache:
                z = encode_in_batches(encode, self._shifted(images, copies, encode is None))
                if z.ndim != 2 or z.shape[1] != self.latent_dim:
                    raise ValueError(f"encode must give latents [N, {self.latent_dim}], got "
                                     f"{tuple(z.shape)}")
                cache[id(images)] = z
            return [cache[id(images)]]

        for stage in (range(self.num_stages + 1) if stages is None else stages):
            self._check(stage)
            copies = self.positive_copies
            pos = latents(self.positives[stage], copies)
            labelled = latents(self.negatives[stage])
            background = latents(self.background)
            neg = [*background, *labelled]
            for j, p in enumerate(self.positives):
                if j == stage:
                    continue
                keep = self._as_negative(j).repeat(copies)
                if bool(keep.any()):
                    neg += [z if bool(keep.all()) else z[keep] for z in latents(p, copies)]
            if not pos or not neg:
                losses[int(stage)] = float("nan")
                continue
            targets = self._targets(stage).repeat(copies)
            more_pos, more_neg = (extra_latents or {}).get(int(stage), (None, None))
            if more_pos is not None and len(more_pos):
                pos = [torch.cat([pos[0], more_pos.to(pos[0])])]
                targets = torch.cat([targets, torch.ones(len(more_pos))])
            if more_neg is not None and len(more_neg):
                neg.append(more_neg.to(neg[0]))
            pos, neg = pos[0].to(device), torch.cat(neg).to(device)
            lab = labelled[0].to(device) if labelled else None
            if restart:
                self._restart_head(int(stage), device)
            targets = targets.to(device)
            n_unlabelled = len(background[0]) if background else 0
            losses[int(stage)] = self._fit_head(int(stage), pos, neg, steps, targets, lab,
                                                n_unlabelled=n_unlabelled)
            hard = targets >= 1.0
            if self.success is not None and bool(hard.any()):
                self._fit_head(int(stage), pos[hard], neg, steps, targets[hard], lab,
                               heads=self.success, n_unlabelled=n_unlabelled)
        return losses

    def _shifted(self, images: torch.Tensor, copies: int, features: bool) -> torch.Tensor:
        """``images`` ``copies`` times over, each randomly shifted by up to ``image_shift``
        pixels (``images`` itself when shifts are off)."""
        if self.image_shift == 0:
            return images
        if features or images.ndim != 4 or images.shape[-1] != 3:
            raise ValueError(f"image_shift needs images [N, H, W, 3] and an encoder, got "
                             f"items of shape {tuple(images.shape[1:])}"
                             + (" as features (encode=None)" if features else ""))
        chw = images.repeat(copies, 1, 1, 1).permute(0, 3, 1, 2)
        # in parts: the padding is float, and the background holds thousands of frames
        return torch.cat([random_shift(part, self.image_shift, self.generator)
                          for part in chw.split(1024)]).permute(0, 2, 3, 1)

    def _restart_head(self, stage: int, device: torch.device) -> None:
        # seeded from the sampler's generator, so a resumed run restarts as an unbroken one
        for heads in (self.heads, self.success):
            if heads is None:
                continue
            seed = int(torch.randint(2**62, (1,), generator=self.generator))
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                heads[stage] = self._head(self.hidden).to(device)

    def _as_negative(self, stage: int) -> torch.Tensor:
        """Which of C_stage's positives the other classifiers take as negatives (bool)."""
        targets = self._targets(stage)
        if self.other_positives_as_negatives == "hard":
            return targets >= 1.0
        return torch.full_like(targets, bool(self.other_positives_as_negatives), dtype=torch.bool)

    def _targets(self, stage: int) -> torch.Tensor:
        if self.positive_targets[stage] is not None:
            return self.positive_targets[stage]
        return torch.ones(0 if self.positives[stage] is None else len(self.positives[stage]))

    def _negative_batch(self, stage: int, neg: torch.Tensor, labelled: torch.Tensor | None,
                        n: int, heads: nn.ModuleList | None = None, n_unlabelled: int = 0
                        ) -> tuple[torch.Tensor, torch.Tensor]:
        """``n`` negatives for one step: ``labelled_negative_share`` of them from the
        labelled negatives (when any), the rest uniform over all negatives; with
        ``hard_negatives = m`` each part is the top 1/m by logit of m times as many draws.
        Also a bool mask of the ones drawn from the first ``n_unlabelled`` rows of ``neg``
        (the background)."""
        n_lab = 0
        if labelled is not None and len(labelled) and self.labelled_negative_share > 0:
            n_lab = min(n - 1, max(1, round(n * self.labelled_negative_share)))
        parts, masks = [], []
        for source, k, in_pool in ((labelled, n_lab, 0), (neg, n - n_lab, n_unlabelled)):
            if k <= 0:
                continue
            idx = torch.randint(len(source), (k * self.hard_negatives,),
                                generator=self.generator).to(source.device)
            x = source[idx]
            if self.hard_negatives > 1:
                with torch.no_grad():
                    top = self._logits(x, stage, heads or self.heads).topk(k).indices
                x, idx = x[top], idx[top]
            parts.append(x)
            masks.append(idx < in_pool)
        return torch.cat(parts), torch.cat(masks)

    def _fit_head(self, stage: int, pos: torch.Tensor, neg: torch.Tensor, steps: int,
                  targets: torch.Tensor, labelled: torch.Tensor | None = None,
                  heads: nn.ModuleList | None = None, n_unlabelled: int = 0) -> float:
        if heads is None:  # the reward's head sets the input standardisation both share
            heads = self.heads
            both = torch.cat([pos, neg])
            self.input_loc[stage] = both.mean(0)
            self.input_scale[stage] = both.std(0).clamp(min=1e-6) if len(both) > 1 else 1.0
        head = heads[stage]
        if isinstance(head, QuadraticHead):
            with torch.no_grad():  # the centre: the positives' mean, weighted by target
                centre = (targets[:, None] * pos).sum(0) / targets.sum()
                head.centre.copy_((centre - self.input_loc[stage]) / self.input_scale[stage])
        opt = torch.optim.Adam(head.parameters(), lr=self.lr, weight_decay=self.weight_decay)
        half = max(1, self.batch_size // 2)
        loss = torch.zeros(())
        prior = self.unlabelled_prior[stage]
        for _ in range(steps):
            ip = torch.randint(len(pos), (half,), generator=self.generator)
            negatives, unlabelled = self._negative_batch(stage, neg, labelled, half, heads,
                                                         n_unlabelled)
            x = torch.cat([pos[ip.to(pos.device)], negatives])
            if self.noise_std > 0:
                x = x + self.noise_std * torch.randn(x.shape, generator=self.generator).to(x)
            y = torch.cat([targets[ip.to(targets.device)], torch.zeros(half).to(targets)]).to(x)
            logits = self._logits(x, stage, heads)
            if prior > 0:
                loss = nn_pu_loss(logits[:half], y[:half], logits[half:], unlabelled, prior)
            else:
                loss = F.binary_cross_entropy_with_logits(logits, y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        return float(loss.detach())

    # ------------------------------------------------------------------- checkpoint
    def get_extra_state(self) -> dict[str, Any]:
        # the training images and the sampler's RNG, so a resumed run refits exactly as an
        # uninterrupted one (and with whatever encoder it has by then)
        state: dict[str, Any] = {"generator": self.generator.get_state()}
        if self.background is not None:
            state["background"] = self.background
        for i in range(self.num_stages + 1):
            if self.positives[i] is not None:
                state[f"positives_{i}"] = self.positives[i]
                state[f"positive_targets_{i}"] = self._targets(i)
            if self.negatives[i] is not None:
                state[f"negatives_{i}"] = self.negatives[i]
        return state

    def set_extra_state(self, state: dict[str, Any]) -> None:
        if "generator" in state:
            self.generator.set_state(state["generator"])
        self.background = state.get("background")
        self.positives = [state.get(f"positives_{i}") for i in range(self.num_stages + 1)]
        # checkpoints from before soft labels hold none: all their positives are hard
        self.positive_targets = [
            state.get(f"positive_targets_{i}", None if p is None else torch.ones(len(p)))
            for i, p in enumerate(self.positives)]
        self.negatives = [state.get(f"negatives_{i}") for i in range(self.num_stages + 1)]


def _priors(prior: float | Sequence[float], num_stages: int) -> list[float]:
    """One unlabelled prior per stage C_0..C_S from a number or a list of S+1."""
    if isinstance(prior, bool | str):
        raise ValueError(f"unlabelled_prior must be a number in [0, 1) or a list of "
                         f"{num_stages + 1}, got {prior!r}")
    values = [prior] * (num_stages + 1) if isinstance(prior, int | float) else list(prior)
    if len(values) != num_stages + 1:
        raise ValueError(f"unlabelled_prior needs one value per classifier C_0..C_{num_stages} "
                         f"({num_stages + 1}), got {len(values)}: {values!r}")
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0.0 <= v < 1.0:
            raise ValueError(f"unlabelled_prior values must be numbers in [0, 1), got {v!r}")
    return [float(v) for v in values]


def nn_pu_loss(pos_logits: torch.Tensor, pos_targets: torch.Tensor, neg_logits: torch.Tensor,
               unlabelled: torch.Tensor, prior: float) -> torch.Tensor:
    """Class-balanced non-negative PU risk (Kiryo et al. 2017) for one minibatch.

    The negatives drawn from the background (``unlabelled``) are unlabelled: a share
    ``prior`` of them are successes. Their negative risk is estimated as
    ``(R_u^- - prior * R_p^-) / (1 - prior)``, the positives' loss as negatives removed; the
    labelled negatives (key-press "no"s, other stages' positives) keep their plain loss.
    Where the estimate goes below 0 (the head has begun to fit the unlabelled successes as
    negatives), the step instead pushes it back up, as nnPU's defitting step does.
    """
    risk_pos = F.binary_cross_entropy_with_logits(pos_logits, pos_targets)  # as without PU
    weight = pos_targets / pos_targets.sum().clamp(min=1e-6)  # a soft label: a success's odds
    pos_as_neg = (weight * F.binary_cross_entropy_with_logits(
        pos_logits, torch.zeros_like(pos_logits), reduction="none")).sum()
    neg_loss = F.binary_cross_entropy_with_logits(neg_logits, torch.zeros_like(neg_logits),
                                                  reduction="none")
    n_u, n_l = int(unlabelled.sum()), int((~unlabelled).sum())
    labelled = neg_loss[~unlabelled].mean() if n_l else neg_loss.new_zeros(())
    if n_u == 0:
        return 0.5 * risk_pos + 0.5 * labelled
    risk_unl = (neg_loss[unlabelled].mean() - prior * pos_as_neg) / (1.0 - prior)
    if float(risk_unl.detach()) < 0:
        return -risk_unl
    risk_neg = (n_u * risk_unl + n_l * labelled) / (n_u + n_l)
    return 0.5 * risk_pos + 0.5 * risk_neg


@torch.no_grad()
def accuracy(classifiers: StageClassifiers, stage: int, positives: torch.Tensor,
             negatives: torch.Tensor, threshold: float = 0.5) -> dict[str, float]:
    """Held-out accuracy of C_stage on given positive / negative latents.

    ``balanced_accuracy`` (mean of the true-positive and true-negative rates) is the one to
    read when positives are rare.
    """
    tpr = float((classifiers.prob(positives, stage) > threshold).float().mean()) if len(
        positives) else float("nan")
    tnr = float((classifiers.prob(negatives, stage) <= threshold).float().mean()) if len(
        negatives) else float("nan")
    n_p, n_n = len(positives), len(negatives)
    acc = (tpr * n_p + tnr * n_n) / max(1, n_p + n_n) if n_p and n_n else (tpr if n_p else tnr)
    return {"accuracy": acc, "balanced_accuracy": 0.5 * (tpr + tnr), "tpr": tpr, "tnr": tnr,
            "n_pos": n_p, "n_neg": n_n}


@torch.no_grad()
def precision_recall(classifiers: StageClassifiers, latents: torch.Tensor, labels: torch.Tensor,
                     stage: int, threshold: float = 0.5) -> dict[str, float]:
    """Precision / recall / F1 of C_stage against ground truth.

    ``labels`` is bool ``[N]`` (frame is a stage-``stage`` success) or int ``[N]`` stage
    labels (compared ``== stage``), e.g. the simulator's predicates on the frames.
    """
    if labels.shape[0] != latents.shape[0]:
        raise ValueError(f"labels has {labels.shape[0]} rows but latents has {latents.shape[0]}")
    truth = labels.bool() if labels.dtype == torch.bool else labels == stage
    pred = classifiers.prob(latents, stage) > threshold
    tp = int((pred & truth).sum())
    fp = int((pred & ~truth).sum())
    fn = int((~pred & truth).sum())
    tn = int((~pred & ~truth).sum())
    precision = tp / (tp + fp) if tp + fp else float("nan")
    recall = tp / (tp + fn) if tp + fn else float("nan")
    f1 = (2 * precision * recall / (precision + recall)
          if tp and precision + recall > 0 else 0.0 if tp + fp + fn else float("nan"))
    return {"precision": precision, "recall": recall, "f1": f1, "tp": tp, "fp": fp, "fn": fn,
            "tn": tn}

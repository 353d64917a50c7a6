"""Instruction images (paper §III-A): the translated frames at the user's stage time steps.

Frame datasets mark them in the ``instruction`` column (``i`` on stage i's instruction
frame of each demo, 0 on the first frame, -1 elsewhere). Translation is per frame, so only
the marked frames are translated; the result is what translating whole demos and picking
the frames would give.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

import torch
from tensordict import TensorDictBase

from avid_rl import keys
from avid_rl.files import save_figure
from avid_rl.translation.translators import apply_translator


def _check_frames(frames: TensorDictBase) -> None:
    missing = [k for k in (keys.PIXELS, keys.INSTRUCTION, keys.EPISODE) if k not in frames.keys()]
    if missing:
        raise KeyError(f"frames lack {missing} (see avid_rl.data.storage for the layout)")
    if frames.batch_dims != 1:
        raise ValueError(f"frames must be flat [N], got batch size {tuple(frames.batch_size)}")


def delay_instructions(frames: TensorDictBase, delay: int | Sequence[int]) -> TensorDictBase:
    """``frames`` with every stage's instruction mark (i >= 1) moved ``delay`` steps later.

    The paper's user picks the frame where a stage is *completed*; a scripted demo marks
    the first frame its predicate holds, where "cup picked up" is a cup 4 cm off the
    table and looks like the open fingers around it (docs/diagnose.md). ``delay`` is one
    number for every stage or a list of one per stage 1..S (the user's t_i, picked per
    stage: a drawer first counted open is still only a hand's width open). A mark never
    moves past the frame before the next stage's mark or the demo's last frame, so the
    marks keep their order; stage 0 stays on the first frame. No delay returns ``frames``.
    """
    _check_frames(frames)
    instr, episode = frames.get(keys.INSTRUCTION), frames.get(keys.EPISODE)
    stages = int(instr.max()) if instr.numel() else 0
    delays = _delays(delay, stages)
    if not any(delays.values()):
        return frames
    moved = torch.full_like(instr, -1)
    for ep in torch.unique(episode).tolist():
        idx = torch.nonzero(episode == ep).flatten()  # the demo's frames, in time order
        at = {int(instr[j]): k for k, j in enumerate(idx.tolist()) if instr[j] >= 0}
        for stage, k in at.items():
            if stage > 0:
                k = min(k + delays[stage], at.get(stage + 1, idx.numel()) - 1)
            moved[idx[k]] = stage
    out = frames.clone(False)
    out.set(keys.INSTRUCTION, moved)
    return out


def _delays(delay: int | Sequence[int], stages: int) -> dict[int, int]:
    """{stage: steps} for stages 1..``stages`` from one number or a list of one per stage."""
    if isinstance(delay, bool) or not isinstance(delay, int | Sequence) or isinstance(delay,
                                                                                     str):
        raise ValueError(f"instruction delay must be a whole number of steps >= 0 or a list "
                         f"of one per stage, got {delay!r}")
    values = [delay] * stages if isinstance(delay, int) else list(delay)
    if not isinstance(delay, int) and len(values) < stages:
        raise ValueError(f"instruction delay needs one value per stage, and the demos mark "
                         f"stages 1..{stages}; got {len(values)}: {values!r}")
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"instruction delay must be whole numbers of steps >= 0, got {v!r}")
    return {i + 1: v for i, v in enumerate(values)}


def instruction_images(frames: TensorDictBase, translate: Callable
                       ) -> dict[int, torch.Tensor]:
    """``{i: uint8 [n_i, H, W, 3]}`` for i = 0..S: each demo's translated stage-i frame.

    ``translate`` is any translator (module on pixels, ``CycleGANTranslate``, oracle).
    Raises ``ValueError`` if no frame is marked or if stage numbers skip a value.
    """
    _check_frames(frames)
    instr = frames.get(keys.INSTRUCTION)
    marked = torch.nonzero(instr >= 0).flatten()
    if marked.numel() == 0:
        raise ValueError("no instruction frames (instruction >= 0) in the frames given")
    sub = frames[marked]
    if not isinstance(sub, TensorDictBase):  # pragma: no cover - defensive
        raise TypeError("indexing frames did not give a TensorDict")
    translated = apply_translator(translate, sub.to_tensordict())
    stages = sub.get(keys.INSTRUCTION)
    num = int(stages.max())
    out: dict[int, torch.Tensor] = {}
    for i in range(num + 1):
        sel = stages == i
        if not sel.any():
            raise ValueError(f"no frame marks instruction {i} (stages present: "
                             f"{sorted(set(stages.tolist()))})")
        out[i] = translated[sel]
    return out


def save_instruction_figure(frames: TensorDictBase, translate: Callable,
                            path: str | os.PathLike, episodes: Sequence[int] | None = None,
                            stage_names: Sequence[str] | None = None) -> Path:
    """Paper Fig. 4 analogue: per demo, human stage frames (row) over their translations (row).

    ``episodes`` picks demo ids (default: the first demo). ``stage_names`` labels columns
    0..S (default "stage i", with 0 as "initial").
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _check_frames(frames)
    ep_col = frames.get(keys.EPISODE)
    if episodes is None:
        episodes = [int(ep_col[0])]
    instr = frames.get(keys.INSTRUCTION)
    rows: list[tuple[str, torch.Tensor]] = []
    num = None
    for ep in episodes:
        idx = torch.nonzero((ep_col == ep) & (instr >= 0)).flatten()
        if idx.numel() == 0:
            raise ValueError(f"episode {ep} has no instruction frames")
        order = idx[torch.argsort(instr[idx])]
        sub = frames[order].to_tensordict()
        if num is None:
            num = order.numel()
        elif order.numel() != num:
            raise ValueError(f"episode {ep} has {order.numel()} instruction frames, expected {num}")
        rows.append((f"human (demo {ep})", sub.get(keys.PIXELS)))
        rows.append(("translated", apply_translator(translate, sub)))
    assert num is not None
    if stage_names is None:
        stage_names = ["initial"] + [f"stage {i}" for i in range(1, num)]
    if len(stage_names) != num:
        raise ValueError(f"{len(stage_names)} stage names for {num} instruction frames")
    fig, axes = plt.subplots(len(rows), num, figsize=(1.5 * num + 0.6, 1.6 * len(rows)),
                             squeeze=False)
    for r, (label, imgs) in enumerate(rows):
        for c in range(num):
            ax = axes[r][c]
            ax.imshow(imgs[c].cpu().numpy())
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(stage_names[c], fontsize=8)
            if c == 0:
                ax.set_ylabel(label, fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=100)
    plt.close(fig)
    return path


SelectFrames = Callable[[int, torch.Tensor, dict[int, int]], torch.Tensor]
"""(stage, the demo's steps ``t``, {stage: its instruction step}) -> bool mask over ``t``."""


def _demo_picks(frames: TensorDictBase, select: SelectFrames
                ) -> dict[int, tuple[torch.Tensor, torch.Tensor]]:
    """``{i: (indices, steps_before)}``: per marked stage ``i``, the frames ``select`` picks in
    every demo (demo by demo, in time order) and how many steps each lies before that demo's
    stage-``i`` instruction frame."""
    instr, episode = frames.get(keys.INSTRUCTION), frames.get(keys.EPISODE)
    step = frames.get(keys.STEP) if keys.STEP in frames.keys() else None
    picks: dict[int, list[tuple[torch.Tensor, torch.Tensor]]] = {}
    for ep in torch.unique(episode).tolist():
        idx = torch.nonzero(episode == ep).flatten()
        t = step[idx] if step is not None else torch.arange(idx.numel())
        marks = {int(instr[j]): int(t[k]) for k, j in enumerate(idx.tolist()) if instr[j] >= 0}
        for stage in marks:
            sel = select(stage, t, marks)
            if sel.any():
                picks.setdefault(stage, []).append((idx[sel], marks[stage] - t[sel]))
    return {s: (torch.cat([i for i, _ in p]), torch.cat([b for _, b in p]))
            for s, p in sorted(picks.items())}


def _translated_demo_frames(frames: TensorDictBase, translate: Callable,
                            select: SelectFrames) -> dict[int, torch.Tensor]:
    """``{i: uint8 [m_i, H, W, 3]}``: per demo and marked stage ``i``, the frames ``select``
    picks, translated; each frame is translated once even when several stages pick it."""
    picks = _demo_picks(frames, select)
    if not picks:
        return {}
    chosen = torch.unique(torch.cat([idx for idx, _ in picks.values()]))  # sorted
    translated = apply_translator(translate, frames[chosen].to_tensordict())
    return {s: translated[torch.searchsorted(chosen, idx)] for s, (idx, _) in picks.items()}


def demo_negatives(frames: TensorDictBase, translate: Callable, margin: int = 2
                   ) -> dict[int, torch.Tensor]:
    """``{i: uint8 [m_i, H, W, 3]}``: translated demo frames on which stage ``i`` is *not*
    done yet, negatives for C_i that share the translation's look.

    For stage ``i >= 1``: every frame of a demo at least ``margin`` steps before its stage-i
    instruction frame; for stage 0 (the initial state): the frames from the stage-1
    instruction frame on. Without them the classifiers can separate "translated" from
    "real" instead of "done" from "not done" (AVID §IV-A's concern, in the other direction).
    """
    _check_frames(frames)
    if margin < 0:
        raise ValueError(f"margin must be >= 0, got {margin}")

    def select(stage: int, t: torch.Tensor, marks: dict[int, int]) -> torch.Tensor:
        if stage == 0:
            return t >= marks.get(1, marks[0] + 1)
        return t <= marks[stage] - margin

    return _translated_demo_frames(frames, translate, select)


def _approach_select(window: int) -> SelectFrames:
    if window < 0:
        raise ValueError(f"window must be >= 0, got {window}")

    def select(stage: int, t: torch.Tensor, marks: dict[int, int]) -> torch.Tensor:
        if stage == 0:
            return torch.zeros_like(t, dtype=torch.bool)
        return (t >= marks[stage] - window) & (t < marks[stage])

    return select


def approach_positives(frames: TensorDictBase, translate: Callable, window: int
                       ) -> dict[int, torch.Tensor]:
    """``{i: uint8 [m_i, H, W, 3]}``: the ``window`` translated demo frames just before each
    stage-i instruction frame (i >= 1), as extra positives for C_i.

    The paper's C_i sees only the instruction frame itself, so its slope ends at the goal;
    the last steps of the demo's approach widen the positive region along the path that
    leads there (docs/diagnose.md). ``window=0`` gives nothing (the paper).
    :func:`approach_targets` gives each of them its soft label.
    """
    _check_frames(frames)
    select = _approach_select(window)
    if window == 0:
        return {}
    return _translated_demo_frames(frames, translate, select)


def hold_positives(frames: TensorDictBase, translate: Callable, window: int
                   ) -> dict[int, torch.Tensor]:
    """``{i: uint8 [m_i, H, W, 3]}``: up to ``window`` translated demo frames just *after*
    each stage-i instruction frame (i >= 1), as extra hard positives for C_i.

    Stage i is done on them too (the demo has not reached stage i+1's mark yet), so they
    are positives by the person's own marks. Ten instruction frames leave C_i a narrow bump
    around each; the frames after the mark widen it over the poses a finished stage
    takes (docs/diagnose.md). ``window=0`` gives nothing (the paper).
    """
    _check_frames(frames)
    if window < 0:
        raise ValueError(f"window must be >= 0, got {window}")
    if window == 0:
        return {}

    def select(stage: int, t: torch.Tensor, marks: dict[int, int]) -> torch.Tensor:
        if stage == 0:
            return torch.zeros_like(t, dtype=torch.bool)
        end = marks.get(stage + 1, int(t.max()) + 1)
        return (t > marks[stage]) & (t <= marks[stage] + window) & (t < end)

    return _translated_demo_frames(frames, translate, select)


def approach_targets(frames: TensorDictBase, window: int, decay: float, scale: float = 1.0
                     ) -> dict[int, torch.Tensor]:
    """``{i: float [m_i]}``: the soft label ``scale * decay**k`` of each frame
    :func:`approach_positives` returns (same order), ``k`` the steps it lies before the
    instruction frame (``k >= 1``). ``decay=1, scale=1`` labels them all 1 (hard
    positives); below 1, log C_i of a frame is taught ``log(scale) + k log(decay)``, a
    time-to-goal along the demo's approach. ``scale`` sets the step from the last
    approach frame up to the goal (label 1) apart from the slope: the frame just before a
    grasp (open fingers at the handle) is not done."""
    _check_frames(frames)
    if not 0.0 < decay <= 1.0:
        raise ValueError(f"decay must be in (0, 1], got {decay}")
    if not 0.0 < scale <= 1.0:
        raise ValueError(f"scale must be in (0, 1], got {scale}")
    return {s: scale * torch.tensor(decay, dtype=torch.float32) ** before.float()
            for s, (_, before) in _demo_picks(frames, _approach_select(window)).items()}

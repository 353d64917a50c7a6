"""Feedback oracles: who answers "did the robot complete this stage?".

In the paper a person presses a key. Here the same question goes to a
:class:`FeedbackOracle`, picked by the Hydra group ``oracle=``:

- ``sim``: the ground-truth stage predicate from privileged simulator state;
- ``noisy``: ``sim`` answering wrongly with probability ``p`` (seeded);
- ``keyboard``: a real person at a terminal (frame saved as PNG, optional ANSI preview, y/n);
- ``scripted``: replays the answers of a saved query log, for exact reruns.

Every oracle counts its queries by outcome and, once :meth:`FeedbackOracle.open_log` was
called, appends one JSON line per query (time, stage, attempt, kind, classifier probability,
answer, ground truth where the frame carries predicates) to a query log. The log is flushed
and fsynced per line, and :meth:`open_log` truncates it to a known line count, which is how a
resumed run drops lines written after its last checkpoint.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import torch
from tensordict import TensorDictBase

from avid_rl import keys
from avid_rl.files import atomic_write_text


def stage_reached(predicates: torch.Tensor | np.ndarray, stage: int, reverse: bool = False,
                  stage0_predicate: bool = False) -> bool:
    """Strict ground truth: is the scene *at* ``stage``?

    ``predicates`` is the env's bool vector. By default it has ``S`` entries, entry ``i-1``
    being stage ``i``'s predicate, and stage 0 (the initial state) means "no predicate
    holds"; with ``stage0_predicate`` it has ``S+1`` entries and entry ``i`` is stage ``i``.
    Forward, stage ``i`` is reached when its predicate holds. Going back (the reverse pass)
    stage ``i`` is reached when its predicate holds and no later stage's does (the cup back
    in the gripper, not still in the machine).
    """
    p = np.asarray(torch.as_tensor(predicates).cpu().numpy(), dtype=bool).reshape(-1)
    if p.size == 0:
        raise ValueError("predicates is empty")
    if not stage0_predicate:
        p = np.concatenate([[not p.any()], p])
    if not 0 <= stage < p.size:
        raise ValueError(f"stage {stage} outside 0..{p.size - 1}")
    if not p[stage]:
        return False
    if reverse or stage == 0:
        return not bool(p[stage + 1:].any())
    return True


class FeedbackOracle:
    """Answers success queries; counts them by outcome; logs each one.

    Subclasses implement :meth:`answer`. :meth:`query` is what the trainer calls.
    """

    #: True when a person answers (the trainer then never asks about frames it was not
    #: going to ask about, and the report calls answers "key presses").
    human = False

    def __init__(self, stage0_predicate: bool = False) -> None:
        self.stage0_predicate = stage0_predicate
        self.counts = {"success": 0, "failure": 0}
        self._log: TextIO | None = None
        self.log_path: Path | None = None

    # -- the interface ---------------------------------------------------------------------
    def query(self, frame: TensorDictBase, stage: int, attempt: int, prob: float, *,
              kind: str = "attempt", reverse: bool = False, extra: dict[str, Any] | None = None
              ) -> bool:
        """Ask whether ``frame`` shows ``stage`` reached; count and log the answer.

        ``frame`` holds ``pixels`` (uint8 [H, W, 3]) and, in simulation, ``("state",
        "predicates")``; ``attempt`` is the trainer's global attempt index; ``prob`` the
        classifier's C_stage on this frame; ``kind`` is ``"attempt"`` (end of an MPC attempt)
        or ``"explore"`` (during EXPLORE); ``reverse`` marks the reverse pass.
        """
        truth = self.ground_truth(frame, stage, reverse)
        answer = bool(self.answer(frame, stage, attempt, prob, kind=kind, reverse=reverse,
                                  truth=truth))
        self.counts["success" if answer else "failure"] += 1
        record = {"time": time.time(), "query": self.num_queries - 1, "stage": int(stage),
                  "attempt": int(attempt), "kind": kind, "reverse": bool(reverse),
                  "prob": float(prob), "answer": answer, "truth": truth}
        if extra:
            record.update(extra)
        self._write(record)
        return answer

    def answer(self, frame: TensorDictBase, stage: int, attempt: int, prob: float, *, kind: str,
               reverse: bool, truth: bool | None) -> bool:
        raise NotImplementedError

    @property
    def num_queries(self) -> int:
        return self.counts["success"] + self.counts["failure"]

    def ground_truth(self, frame: TensorDictBase, stage: int, reverse: bool) -> bool | None:
        """The strict predicate answer, or None when the frame carries no predicates."""
        if keys.PREDICATES not in frame.keys(True, True):
            return None
        return stage_reached(frame.get(keys.PREDICATES), stage, reverse, self.stage0_predicate)

    # -- query log ---------------------------------------------------------------------------
    def open_log(self, path: str | os.PathLike, keep_lines: int | None = None) -> None:
        """Append further queries to ``path``; first cut it to ``keep_lines`` lines if given.

        Truncation is how a resumed trainer drops queries logged after its last checkpoint.
        """
        self.close_log()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if keep_lines is not None:
            lines = path.read_text().splitlines(keepends=True) if path.exists() else []
            if len(lines) < keep_lines:
                raise ValueError(f"query log {str(path)!r} has {len(lines)} lines, checkpoint "
                                 f"expects at least {keep_lines}")
            atomic_write_text(path, "".join(lines[:keep_lines]))
        self.log_path = path
        self._log = path.open("a")

    def close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None

    def _write(self, record: dict[str, Any]) -> None:
        if self._log is None:
            return
        self._log.write(json.dumps(record) + "\n")
        self._log.flush()
        os.fsync(self._log.fileno())

    # -- checkpointing -----------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {"counts": dict(self.counts)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.counts = {k: int(v) for k, v in state["counts"].items()}


class SimOracle(FeedbackOracle):
    """Ground truth from the privileged stage predicates (the simulated perfect supervisor)."""

    def answer(self, frame, stage, attempt, prob, *, kind, reverse, truth):  # noqa: D102
        if truth is None:
            raise ValueError("sim oracle needs ('state', 'predicates') in the queried frame")
        return truth


class NoisyOracle(SimOracle):
    """The sim oracle answering wrongly with probability ``p``: a careless supervisor."""

    def __init__(self, p: float = 0.1, seed: int = 0, stage0_predicate: bool = False) -> None:
        super().__init__(stage0_predicate)
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"noisy oracle: p must be in [0, 1], got {p}")
        self.p = p
        self.rng = np.random.default_rng(seed)

    def answer(self, frame, stage, attempt, prob, *, kind, reverse, truth):  # noqa: D102
        correct = super().answer(frame, stage, attempt, prob, kind=kind, reverse=reverse,
                                 truth=truth)
        return (not correct) if self.rng.random() < self.p else correct

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "rng": json.dumps(self.rng.bit_generator.state)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.rng.bit_generator.state = json.loads(state["rng"])


class ScriptedOracle(FeedbackOracle):
    """Replays the answers of a query log (JSONL written by any oracle), for exact reruns.

    Each query must match the next log record's ``stage``, ``kind`` and ``reverse`` (and
    ``attempt`` when ``check_attempt``); a mismatch or an exhausted log is an error, because
    silently answering a different question would make the "exact rerun" a lie.
    """

    def __init__(self, log: str | os.PathLike, check_attempt: bool = True,
                 stage0_predicate: bool = False) -> None:
        super().__init__(stage0_predicate)
        path = Path(log)
        if not path.is_file():
            raise FileNotFoundError(f"scripted oracle: no answer log at {str(path)!r}")
        self.source = path
        self.records = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        self.check_attempt = check_attempt
        self.position = 0

    def answer(self, frame, stage, attempt, prob, *, kind, reverse, truth):  # noqa: D102
        if self.position >= len(self.records):
            raise RuntimeError(f"scripted oracle: answer log {str(self.source)!r} ran out after "
                               f"{len(self.records)} answers (query stage={stage}, "
                               f"attempt={attempt})")
        rec = self.records[self.position]
        got = {"stage": stage, "kind": kind, "reverse": reverse}
        want = {"stage": rec["stage"], "kind": rec.get("kind", "attempt"),
                "reverse": rec.get("reverse", False)}
        if self.check_attempt:
            got["attempt"], want["attempt"] = attempt, rec["attempt"]
        if got != want:
            raise RuntimeError(f"scripted oracle: query {self.position} is {got} but the log "
                               f"{str(self.source)!r} recorded {want}")
        self.position += 1
        return bool(rec["answer"])

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "position": self.position}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.position = int(state["position"])


def ansi_preview(pixels: np.ndarray, width: int = 32) -> str:
    """A 24-bit colour terminal picture of ``pixels`` (two image rows per text row)."""
    img = np.asarray(pixels)
    h, w = img.shape[:2]
    step = max(1, w // width)
    img = img[::step, ::step]
    if img.shape[0] % 2:
        img = img[:-1]
    rows = []
    for y in range(0, img.shape[0], 2):
        cells = []
        for x in range(img.shape[1]):
            (r1, g1, b1), (r2, g2, b2) = img[y, x, :3], img[y + 1, x, :3]
            cells.append(f"\x1b[38;2;{r1};{g1};{b1}m\x1b[48;2;{r2};{g2};{b2}m\u2580")
        rows.append("".join(cells) + "\x1b[0m")
    return "\n".join(rows)


def ascii_preview(pixels: np.ndarray, width: int = 32) -> str:
    """A grey-level ASCII picture of ``pixels``, for terminals without colour."""
    ramp = " .:-=+*#%@"
    img = np.asarray(pixels)[..., :3].astype(np.float32).mean(-1)
    step = max(1, img.shape[1] // width)
    img = img[:: 2 * step, ::step]
    idx = np.clip((img / 256.0 * len(ramp)).astype(int), 0, len(ramp) - 1)
    return "\n".join("".join(ramp[i] for i in row) for row in idx)


class KeyboardOracle(FeedbackOracle):
    """A real person answers at a terminal: the trainer's equivalent of the paper's key press.

    Each query saves the frame as ``<frames_dir>/query_<n>.png``, prints its path, the stage
    and the classifier's probability, optionally a preview (``preview="ansi"`` colour,
    ``"ascii"``, or ``"none"``), then reads one key: ``y`` = success, ``n`` = failure; any
    other key is re-asked. With ``single_key`` the terminal is put in cbreak mode, so no Enter
    is needed. If the input is not a terminal the oracle raises at once instead of hanging
    on a pipe that never answers.
    """

    human = True

    def __init__(self, frames_dir: str | os.PathLike = "queries", preview: str = "ansi",
                 preview_width: int = 32, single_key: bool = True,
                 stage_names: list[str] | None = None, stdin: TextIO | None = None,
                 stdout: TextIO | None = None, stage0_predicate: bool = False) -> None:
        super().__init__(stage0_predicate)
        if preview not in ("ansi", "ascii", "none"):
            raise ValueError(f"keyboard oracle: preview must be ansi, ascii or none, "
                             f"got {preview!r}")
        self.frames_dir = Path(frames_dir)
        self.preview = preview
        self.preview_width = preview_width
        self.single_key = single_key
        self.stage_names = list(stage_names) if stage_names else None
        self.stdin = stdin
        self.stdout = stdout

    def _streams(self) -> tuple[TextIO, TextIO]:
        fin = self.stdin if self.stdin is not None else sys.stdin
        fout = self.stdout if self.stdout is not None else sys.stdout
        if fin is None or not fin.isatty():
            raise RuntimeError("keyboard oracle needs an interactive terminal on stdin (it asks "
                               "a person y/n); stdin is not a TTY. Run in a terminal, or use "
                               "oracle=sim / oracle=scripted for unattended runs.")
        return fin, fout

    def answer(self, frame, stage, attempt, prob, *, kind, reverse, truth):  # noqa: D102
        fin, fout = self._streams()
        import imageio.v3 as iio

        pixels = np.asarray(torch.as_tensor(frame.get(keys.PIXELS)).cpu().numpy(), dtype=np.uint8)
        self.frames_dir.mkdir(parents=True, exist_ok=True)
        png = self.frames_dir / f"query_{self.num_queries:05d}.png"
        iio.imwrite(png, pixels)
        name = f"stage {stage}"
        if self.stage_names and 0 <= stage < len(self.stage_names):
            name += f" ({self.stage_names[stage]})"
        where = "back to " if reverse else ""
        fout.write(f"\n[AVID query {self.num_queries}] attempt {attempt} ({kind}): did the robot "
                   f"get {where}{name}?  classifier p={prob:.2f}\n  frame: {png.resolve()}\n")
        if self.preview == "ansi":
            fout.write(ansi_preview(pixels, self.preview_width) + "\n")
        elif self.preview == "ascii":
            fout.write(ascii_preview(pixels, self.preview_width) + "\n")
        while True:
            fout.write("  success? [y/n] ")
            fout.flush()
            key = self._read_key(fin)
            if key == "":
                raise EOFError("keyboard oracle: the terminal closed before an answer")
            key = key.strip().lower()
            fout.write(key + "\n" if self.single_key else "")
            if key in ("y", "yes"):
                return True
            if key in ("n", "no"):
                return False
            fout.write(f"  please press y or n (got {key!r})\n")

    def _read_key(self, fin: TextIO) -> str:
        if not self.single_key:
            return fin.readline()
        import termios
        import tty

        fd = fin.fileno()
        old = termios.tcgetattr(fd)
        try:
            tty.setcbreak(fd, termios.TCSANOW)  # TCSAFLUSH would drop a key typed early
            return os.read(fd, 1).decode(errors="replace")
        finally:
            termios.tcsetattr(fd, termios.TCSADRAIN, old)


def read_query_log(path: str | os.PathLike) -> list[dict[str, Any]]:
    """The records of a JSONL query log (FileNotFoundError naming it if absent)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no query log at {str(path)!r}")
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def write_query_csv(records: list[dict[str, Any]], path: str | os.PathLike) -> Path:
    """The query log as CSV (same columns), for spreadsheets."""
    import csv

    path = Path(path)
    cols = ["query", "time", "stage", "attempt", "kind", "reverse", "prob", "answer", "truth"]
    extra = sorted({k for r in records for k in r} - set(cols))
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols + extra)
        w.writeheader()
        for r in records:
            w.writerow(r)
    return path

"""Feedback oracles: ground truth, noise, replay, a person at a (pseudo-)terminal, the log."""

from __future__ import annotations

import io
import json
import os
import select
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from avid_rl.learning.oracles import (
    KeyboardOracle,
    NoisyOracle,
    ScriptedOracle,
    SimOracle,
    ansi_preview,
    ascii_preview,
    read_query_log,
    stage_reached,
    write_query_csv,
)

ROOT = Path(__file__).resolve().parent.parent


def frame(*preds: bool) -> TensorDict:
    return TensorDict({"pixels": torch.full((8, 8, 3), 200, dtype=torch.uint8),
                       "state": TensorDict({"predicates": torch.tensor(preds)}, [])}, [])


def test_stage_reached_forward_reverse_and_stage0() -> None:
    assert stage_reached([True, False, False], 1)
    assert stage_reached([True, True, False], 1)  # forward: stage 1's predicate holds
    assert not stage_reached([True, True, False], 1, reverse=True)  # back: stage 2 still holds
    assert stage_reached([True, False, False], 1, reverse=True)
    assert stage_reached([False, False, False], 0) and not stage_reached([True, False, False], 0)
    assert not stage_reached([False, True, False], 3)
    # an env that gives stage 0 its own predicate
    assert stage_reached([True, False], 0, stage0_predicate=True)
    assert not stage_reached([False, False], 0, stage0_predicate=True)
    with pytest.raises(ValueError, match="stage 4"):
        stage_reached([True, False, False], 4)


def test_sim_oracle_counts_and_logs(tmp_path) -> None:
    o = SimOracle()
    o.open_log(tmp_path / "q.jsonl")
    assert o.query(frame(True, False), stage=1, attempt=0, prob=0.9) is True
    assert o.query(frame(True, False), stage=2, attempt=1, prob=0.85, kind="explore") is False
    assert o.query(frame(True, True), stage=1, attempt=2, prob=0.81, reverse=True) is False
    assert o.counts == {"success": 1, "failure": 2} and o.num_queries == 3
    o.close_log()
    recs = read_query_log(tmp_path / "q.jsonl")
    assert [r["answer"] for r in recs] == [True, False, False]
    assert [r["truth"] for r in recs] == [True, False, False]
    assert recs[1]["kind"] == "explore" and recs[2]["reverse"] is True
    assert {"time", "stage", "attempt", "prob", "answer", "truth", "query"} <= set(recs[0])
    assert recs[0]["prob"] == pytest.approx(0.9)
    csv_path = write_query_csv(recs, tmp_path / "q.csv")
    assert csv_path.read_text().splitlines()[0].startswith("query,time,stage,attempt")
    # a resumed trainer cuts the log back to its checkpoint's count
    o.open_log(tmp_path / "q.jsonl", keep_lines=1)
    o.close_log()
    assert len(read_query_log(tmp_path / "q.jsonl")) == 1
    with pytest.raises(ValueError, match="expects at least 5"):
        o.open_log(tmp_path / "q.jsonl", keep_lines=5)


def test_sim_oracle_needs_predicates() -> None:
    bare = TensorDict({"pixels": torch.zeros(4, 4, 3, dtype=torch.uint8)}, [])
    with pytest.raises(ValueError, match="predicates"):
        SimOracle().query(bare, 1, 0, 0.9)


def test_noisy_oracle_flips_seeded_and_resumes() -> None:
    f = frame(True, False)
    assert all(NoisyOracle(p=0.0).query(f, 1, i, 0.9) for i in range(20))
    assert not any(NoisyOracle(p=1.0).query(f, 1, i, 0.9) for i in range(20))
    a, b = NoisyOracle(p=0.3, seed=7), NoisyOracle(p=0.3, seed=7)
    ans_a = [a.query(f, 1, i, 0.9) for i in range(50)]
    assert ans_a == [b.query(f, 1, i, 0.9) for i in range(50)]
    assert 5 < ans_a.count(False) < 25  # about 30% wrong
    state = a.state_dict()
    nxt = [a.query(f, 1, i, 0.9) for i in range(10)]
    c = NoisyOracle(p=0.3, seed=999)
    c.load_state_dict(state)
    assert [c.query(f, 1, i, 0.9) for i in range(10)] == nxt
    assert c.counts == a.counts
    with pytest.raises(ValueError, match="p must be"):
        NoisyOracle(p=1.5)


def test_scripted_oracle_replays_and_checks(tmp_path) -> None:
    log = tmp_path / "answers.jsonl"
    rec = SimOracle()
    rec.open_log(log)
    rec.query(frame(True, False), 1, 0, 0.9)
    rec.query(frame(False, False), 2, 1, 0.9, kind="explore")
    rec.close_log()
    rep = ScriptedOracle(log)
    # answers come from the log, not from the frame
    assert rep.query(frame(False, False), 1, 0, 0.9) is True
    state = rep.state_dict()
    with pytest.raises(RuntimeError, match="recorded"):
        rep.query(frame(False, False), 2, 1, 0.9, kind="attempt")  # kind differs
    rep.load_state_dict(state)
    assert rep.query(frame(True, True), 2, 1, 0.9, kind="explore") is False
    with pytest.raises(RuntimeError, match="ran out after 2"):
        rep.query(frame(True, False), 1, 2, 0.9)
    with pytest.raises(FileNotFoundError, match="nope.jsonl"):
        ScriptedOracle(tmp_path / "nope.jsonl")


def test_keyboard_oracle_without_terminal_fails_fast(tmp_path) -> None:
    o = KeyboardOracle(frames_dir=tmp_path, stdin=io.StringIO("y\n"), stdout=io.StringIO())
    with pytest.raises(RuntimeError, match="not a TTY"):
        o.query(frame(True), 1, 0, 0.9)
    assert o.num_queries == 0
    with pytest.raises(ValueError, match="preview"):
        KeyboardOracle(preview="sixel")


KEYBOARD_SCRIPT = textwrap.dedent("""
    import avid_rl, torch
    from tensordict import TensorDict
    from avid_rl.learning.oracles import KeyboardOracle
    f = TensorDict({{"pixels": torch.full((16, 16, 3), 90, dtype=torch.uint8)}}, [])
    keys = KeyboardOracle(frames_dir={frames!r}, preview="ansi", stage_names=["start", "cup up"])
    a = keys.query(f, 1, 0, 0.91)
    b = keys.query(f, 1, 1, 0.82)
    line = KeyboardOracle(frames_dir={frames!r}, preview="ascii", single_key=False)
    c = line.query(f, 1, 2, 0.88)
    print("RESULT", a, b, c, keys.counts["success"], keys.counts["failure"], flush=True)
""")


def _read_until(fd: int, marker: str, buf: list[str], timeout: float = 90.0) -> str:
    end = time.monotonic() + timeout
    while marker not in "".join(buf):
        left = end - time.monotonic()
        if left <= 0:
            raise AssertionError(f"timed out waiting for {marker!r}; got {''.join(buf)!r}")
        ready, _, _ = select.select([fd], [], [], left)
        if ready:
            try:
                chunk = os.read(fd, 4096).decode(errors="replace")
            except OSError:
                chunk = ""
            if not chunk:
                raise AssertionError(f"terminal closed before {marker!r}; got {''.join(buf)!r}")
            buf.append(chunk)
    text = "".join(buf)
    cut = text.index(marker) + len(marker)
    buf[:] = [text[cut:]]
    return text[:cut]


def test_keyboard_oracle_through_a_pseudo_terminal(tmp_path) -> None:
    master, slave = os.openpty()
    script = KEYBOARD_SCRIPT.format(frames=str(tmp_path / "frames"))
    proc = subprocess.Popen([sys.executable, "-c", script], stdin=slave, stdout=slave,
                            stderr=subprocess.PIPE, env={**os.environ, "PYTHONPATH": str(ROOT)})
    os.close(slave)
    buf: list[str] = []
    try:
        first = _read_until(master, "success? [y/n] ", buf)
        assert "stage 1 (cup up)" in first and "p=0.91" in first
        assert "query_00000.png" in first and "\x1b[38;2;" in first  # path + ANSI preview
        os.write(master, b"x")  # not y/n: asked again
        again = _read_until(master, "success? [y/n] ", buf)
        assert "please press y or n" in again
        os.write(master, b"y")
        _read_until(master, "success? [y/n] ", buf)
        os.write(master, b"N")
        _read_until(master, "success? [y/n] ", buf)  # line mode: needs Enter
        os.write(master, b"maybe\n")
        _read_until(master, "success? [y/n] ", buf)
        os.write(master, b"yes\n")
        result = _read_until(master, "RESULT", buf)
        tail = _read_until(master, "\n", buf)
        assert result.endswith("RESULT")
        assert tail.split() == ["True", "False", "True", "1", "1"]
        assert proc.wait(timeout=30) == 0, proc.stderr.read().decode()
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
        proc.stderr.close()
    pngs = sorted(p.name for p in (tmp_path / "frames").iterdir())
    assert pngs == ["query_00000.png", "query_00001.png"]  # line oracle overwrote query 0


def test_previews() -> None:
    img = np.zeros((64, 64, 3), np.uint8)
    img[:, 32:] = 255
    ascii_art = ascii_preview(img, width=16).splitlines()
    assert len(ascii_art) == 8 and all(len(r) == 16 for r in ascii_art)
    assert ascii_art[0].startswith(" " * 8) and ascii_art[0].endswith("@" * 8)
    ansi = ansi_preview(img, width=16).splitlines()
    assert len(ansi) == 8 and "\x1b[38;2;255;255;255m" in ansi[0]


def test_oracle_configs_instantiate(tmp_path) -> None:
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    def build(name: str, **over):
        cfg = OmegaConf.merge({"seed": 4}, {"o": OmegaConf.load(ROOT / f"conf/oracle/{name}.yaml")},
                              {"o": over})
        return instantiate(cfg.o)

    assert type(build("sim")) is SimOracle
    noisy = build("noisy")
    assert type(noisy) is NoisyOracle and noisy.p == 0.1
    assert type(build("keyboard", frames_dir=str(tmp_path))) is KeyboardOracle
    log = tmp_path / "a.jsonl"
    log.write_text(json.dumps({"stage": 1, "attempt": 0, "answer": True}) + "\n")
    assert type(build("scripted", log=str(log))) is ScriptedOracle

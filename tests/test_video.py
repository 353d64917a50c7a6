"""Real-video ingestion (avid_rl.data.video) on small generated files."""

from __future__ import annotations

import json

import imageio.v3 as iio
import numpy as np
import pytest
import torch

import avid_rl  # noqa: F401
from avid_rl import keys
from avid_rl.data.storage import load_frames
from avid_rl.data.video import VideoReadError, fit_frames, ingest_videos, read_video


def _frames(t: int, h: int = 48, w: int = 80, seed: int = 0) -> np.ndarray:
    """Flat-colour frames (video codecs keep flat colours) that change over time."""
    rng = np.random.default_rng(seed)
    colours = rng.integers(30, 220, (t, 3))
    return np.broadcast_to(colours[:, None, None, :], (t, h, w, 3)).astype(np.uint8).copy()


def test_ingest_mp4_matches_demo_layout(tmp_path) -> None:
    src = tmp_path / "videos"
    src.mkdir()
    frames = _frames(12)
    iio.imwrite(src / "demo.mp4", frames, fps=10)
    out = tmp_path / "human_demos"
    ingest_videos(src, {"demo.mp4": [4, 9]}, out, image_size=32, progress=False)
    td, meta = load_frames(out)
    assert td.batch_size == (12,)
    assert td[keys.PIXELS].dtype == torch.uint8 and td[keys.PIXELS].shape == (12, 32, 32, 3)
    assert td[keys.INSTRUCTION].tolist() == [0, -1, -1, -1, 1, -1, -1, -1, -1, 2, -1, -1]
    assert td[keys.STAGE].tolist() == [0, 0, 0, 0, 1, 1, 1, 1, 1, 2, 2, 2]
    assert td[keys.STEP].tolist() == list(range(12))
    assert td[keys.EPISODE].tolist() == [0] * 12
    assert td[keys.ACTION].dtype == torch.float32 and not td[keys.ACTION].any()
    # colours survive the codec and the resize (flat frames)
    err = (td[keys.PIXELS].float().mean((1, 2)) - torch.from_numpy(frames).float().mean((1, 2)))
    assert err.abs().max() < 12
    assert meta["num_stages"] == 2 and meta["videos"][0]["stage_steps"] == [4, 9]


def test_corrupt_file_is_named_and_earlier_videos_are_kept(tmp_path) -> None:
    src = tmp_path / "videos"
    src.mkdir()
    iio.imwrite(src / "a.mp4", _frames(8, seed=1), fps=10)
    (src / "b.mp4").write_bytes(b"\x00not a video" * 50)
    out = tmp_path / "out"
    steps = {"a.mp4": [3, 6], "b.mp4": [2, 5]}
    with pytest.raises(VideoReadError, match=r"b\.mp4.*1 videos ingested before it are saved"):
        ingest_videos(src, steps, out, image_size=16, progress=False)
    td, meta = load_frames(out)
    assert td.batch_size == (8,) and [v["file"] for v in meta["videos"]] == ["a.mp4"]

    # fix the file (here: a gif under the listed name's folder) and rerun: a.mp4 is kept as is
    (src / "b.mp4").unlink()
    iio.imwrite(src / "b.gif", _frames(7, seed=2))
    steps = {"a.mp4": [3, 6], "b.gif": [2, 5]}
    ingest_videos(src, steps, out, image_size=16, progress=False)
    td2, meta2 = load_frames(out)
    assert [v["file"] for v in meta2["videos"]] == ["a.mp4", "b.gif"]
    assert torch.equal(td2[keys.PIXELS][:8], td[keys.PIXELS])
    assert td2[keys.EPISODE].tolist() == [0] * 8 + [1] * 7


def test_frame_folder_yaml_steps_and_errors(tmp_path) -> None:
    src = tmp_path / "videos"
    (src / "clip").mkdir(parents=True)
    for i, f in enumerate(_frames(11, h=40, w=40, seed=3)):
        iio.imwrite(src / "clip" / f"frame_{i}.png", f)  # natural order: 2 before 10
    (tmp_path / "steps.yaml").write_text("clip: [5, 10]\n")
    ingest_videos(src, tmp_path / "steps.yaml", tmp_path / "out", image_size=40, progress=False)
    td, _ = load_frames(tmp_path / "out")
    expected = torch.from_numpy(_frames(11, h=40, w=40, seed=3))
    assert torch.equal(td[keys.PIXELS], expected)  # same size: no resampling, exact order

    (tmp_path / "steps.json").write_text(json.dumps({"clip": [5, 11]}))
    with pytest.raises(ValueError, match=r"clip.*past the video's last frame"):
        ingest_videos(src, tmp_path / "steps.json", tmp_path / "o2", progress=False)
    with pytest.raises(FileNotFoundError, match="missing.mp4"):
        ingest_videos(src, {"missing.mp4": [1]}, tmp_path / "o3", progress=False)
    with pytest.raises(ValueError, match="strictly increasing"):
        ingest_videos(src, {"clip": [6, 3]}, tmp_path / "o4", progress=False)
    with pytest.raises(FileNotFoundError, match="nope.yaml"):
        ingest_videos(src, tmp_path / "nope.yaml", tmp_path / "o5", progress=False)


def test_fit_frames_centre_crops() -> None:
    frames = torch.zeros(1, 20, 40, 3, dtype=torch.uint8)
    frames[:, :, 10:30] = 200  # the centre square is all 200, the sides 0
    out = fit_frames(frames, 10)
    assert out.shape == (1, 10, 10, 3) and int(out.min()) == 200
    with pytest.raises(FileNotFoundError, match="ghost.gif"):
        read_video("ghost.gif")


def test_bad_videos_are_described_in_our_words(tmp_path) -> None:
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    with pytest.raises(VideoReadError, match=r"empty\.mp4.*empty \(0 bytes\)"):
        read_video(empty)
    fake = tmp_path / "fake.mp4"
    fake.write_bytes(b"this is a text file, not a video\n" * 20)
    with pytest.raises(VideoReadError, match=r"fake\.mp4.*not a readable mp4 video") as info:
        read_video(fake)
    assert "camera" not in str(info.value)  # not ffmpeg's "camera lost power" guess
    frames = tmp_path / "frames"
    frames.mkdir()
    for i, size in enumerate([32, 32, 24, 32, 40]):
        iio.imwrite(frames / f"{i}.png", np.zeros((size, size, 3), np.uint8))
    with pytest.raises(VideoReadError, match=r"0\.png is 32x32 but 2\.png, 4\.png are not"):
        read_video(frames)

"""Video source: pre-sampling, rotation, caching, damaged files, and the real beer clip."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from conmax3d.errors import InputError, UsageError
from conmax3d.sources import open_source
from conmax3d.sources.video import open_video


def write_video(
    path: Path,
    *,
    n: int = 60,
    size: tuple[int, int] = (64, 48),
    rate: int = 10,
    rotation: float | None = None,
) -> Path:
    """An H.264 video whose frame ``i`` is a flat grey of level ``4 * i`` in its left half and
    white in its right half, so that decoded frames identify themselves."""
    import av

    w, h = size
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=rate, options={"g": "5"})
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        if rotation is not None:
            s.set_display_rotation(rotation)
        for i in range(n):
            a = np.full((h, w, 3), 4 * i, np.uint8)
            a[:, w // 2 :] = 255
            for p in s.encode(av.VideoFrame.from_ndarray(a, format="rgb24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return path


@pytest.fixture
def small_video(tmp_path: Path) -> Path:
    return write_video(tmp_path / "clip.mkv")


def _level(img: np.ndarray) -> float:
    """Grey level of the frame's left (self-identifying) half."""
    return float(img[:, : img.shape[1] // 2 - 2].mean())


def test_every_frame_by_default_with_numbers_and_timestamps(small_video, tmp_path):
    fs = open_source(small_video, cache_dir=tmp_path / "cache")
    assert fs.kind == "video" and fs.root == small_video
    assert len(fs) == 60
    assert fs.size == (64, 48)
    assert fs.meta["fps"] == pytest.approx(10.0)
    r = fs.records[7]
    assert r.name == "frame_000007.png" and r.frame_number == 7
    assert r.timestamp == pytest.approx(0.7)
    assert r.source_path == small_video and r.path.parent.parent == tmp_path / "cache" / "video"
    for i in (0, 7, 59):
        assert abs(_level(fs.load(i)) - 4 * i) < 4


def test_every_fps_and_max_frames(small_video, tmp_path):
    cache = tmp_path / "cache"
    fs = open_video(small_video, every=7, cache_dir=cache)
    assert [r.frame_number for r in fs.records] == list(range(0, 60, 7))
    assert abs(_level(fs.load(2)) - 4 * 14) < 4

    fs = open_video(small_video, fps=2, cache_dir=cache)
    assert [r.frame_number for r in fs.records] == list(range(0, 60, 5))
    assert np.allclose(np.diff([r.timestamp for r in fs.records]), 0.5)

    fs = open_video(small_video, max_frames=5, cache_dir=cache)
    nums = [r.frame_number for r in fs.records]
    assert nums == [0, 15, 30, 44, 59]  # spread over the clip, ends included

    fs = open_video(small_video, fps=3, max_frames=4, cache_dir=cache)
    ts = [r.timestamp for r in fs.records]
    assert len(ts) == 4 and ts[0] == 0.0 and ts[-1] > 5.0

    fs = open_video(small_video, fps=100, cache_dir=cache)  # above the video rate: all
    assert len(fs) == 60


def test_parameter_validation(small_video, tmp_path):
    with pytest.raises(UsageError, match="at most one"):
        open_video(small_video, every=2, fps=1.0, cache_dir=tmp_path)
    with pytest.raises(UsageError, match="every"):
        open_source(small_video, every=0, cache_dir=tmp_path)
    with pytest.raises(UsageError, match="fps"):
        open_source(small_video, fps=0, cache_dir=tmp_path)
    with pytest.raises(UsageError, match="max_frames"):
        open_source(small_video, max_frames=0, cache_dir=tmp_path)


def test_rotation_metadata_makes_frames_upright(tmp_path):
    # Display matrix: rotate 90 degrees counter-clockwise (what players do).
    clip = write_video(tmp_path / "rot.mp4", n=10, size=(64, 48), rotation=90)
    fs = open_video(clip, cache_dir=tmp_path / "cache")
    assert fs.size == (48, 64)
    assert fs.meta["rotation"] == 90
    img = fs.load(9)
    assert img.shape == (64, 48, 3)
    # The white right half of the stored frame ends up on top after a ccw turn.
    assert img[:28].mean() > 240
    assert abs(float(img[36:].mean()) - 36) < 5


def test_extracted_frames_are_reused(tree_digest, small_video, tmp_path):
    cache = tmp_path / "cache"
    before = tree_digest(small_video)
    a = open_video(small_video, every=4, cache_dir=cache)
    stamp = [r.path.stat().st_mtime_ns for r in a.records]
    b = open_video(small_video, every=4, cache_dir=cache)
    assert b.names == a.names and [r.path for r in b.records] == [r.path for r in a.records]
    assert [r.path.stat().st_mtime_ns for r in b.records] == stamp
    assert b.content_hash(3) == a.content_hash(3)
    c = open_video(small_video, every=5, cache_dir=cache)
    assert c.records[0].path.parent != a.records[0].path.parent
    # An incomplete folder (no marker) is not trusted.
    (a.records[0].path.parent / "done.json").unlink()
    d = open_video(small_video, every=4, cache_dir=cache)
    assert d.names == a.names
    assert tree_digest(small_video) == before
    assert not list(cache.glob("video/.*"))  # no temporary folders left behind


def test_truncated_video_yields_decodable_frames_with_a_warning(tmp_path, caplog):
    clip = write_video(tmp_path / "full.mkv", n=60)
    data = clip.read_bytes()
    cut = tmp_path / "cut.mkv"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    with caplog.at_level(logging.WARNING):
        fs = open_video(cut, cache_dir=tmp_path / "cache")
    assert 10 < len(fs) < 60
    assert any("truncated" in r.message or "stopped" in r.message for r in caplog.records)


def test_undecodable_videos_are_input_errors(tmp_path):
    (tmp_path / "junk.mp4").write_bytes(b"\x00" * 1000)
    with pytest.raises(InputError, match="cannot be opened as a video"):
        open_source(tmp_path / "junk.mp4", cache_dir=tmp_path / "cache")
    clip = write_video(tmp_path / "x.mp4", n=20)
    (tmp_path / "half.mp4").write_bytes(clip.read_bytes()[: clip.stat().st_size // 2])
    with pytest.raises(InputError):  # mp4 keeps its index at the end: nothing decodes
        open_source(tmp_path / "half.mp4", cache_dir=tmp_path / "cache")
    assert not list((tmp_path / "cache").glob("video/*"))


def test_video_detected_without_a_known_suffix(tmp_path):
    clip = write_video(tmp_path / "clip.mkv", n=5)
    odd = tmp_path / "clip.data"
    odd.write_bytes(clip.read_bytes())
    fs = open_source(odd, cache_dir=tmp_path / "cache")
    assert fs.kind == "video" and len(fs) == 5


def test_beer_video_max_frames(tree_digest, shared_data, tmp_path):
    video = shared_data / "handheld_yhuoyuh" / "beer" / "Beer.mp4"
    before = tree_digest(video)
    fs = open_source(video, max_frames=5, cache_dir=tmp_path / "cache")
    assert len(fs) == 5
    nums = [r.frame_number for r in fs.records]
    assert nums[0] == 0 and nums[-1] == 705  # 706 frames at 30 fps
    assert np.all(np.diff(nums) > 150)
    assert [r.timestamp for r in fs.records] == pytest.approx([n / 30 for n in nums], abs=1e-3)
    assert fs.size == (284, 504)  # portrait 720x1280
    assert fs.meta["fps"] == pytest.approx(30.0)
    img = fs.load(2)
    assert img.shape == (504, 284, 3) and img.std() > 10
    assert tree_digest(video) == before


class _Interrupt(BaseException):
    """Stands for Ctrl-C or a killed job in the middle of the extraction."""


def _count_writes(monkeypatch, *, fail_after: int | None = None) -> list[int]:
    """Count the frames the extraction encodes; raise _Interrupt after ``fail_after``."""
    from conmax3d.sources import video as video_mod

    real = video_mod._upright
    calls: list[int] = []

    def upright(frame, long_side, size):
        if fail_after is not None and len(calls) >= fail_after:
            raise _Interrupt
        calls.append(1)
        return real(frame, long_side, size)

    monkeypatch.setattr(video_mod, "_upright", upright)
    return calls


def test_an_interrupted_extraction_resumes_from_the_frames_written(
    monkeypatch, small_video, tmp_path, caplog
):
    reference = open_video(small_video, every=2, cache_dir=tmp_path / "fresh")
    cache = tmp_path / "cache"
    with monkeypatch.context() as m:
        _count_writes(m, fail_after=12)
        with pytest.raises(_Interrupt):
            open_video(small_video, every=2, cache_dir=cache)
    partial = [p for p in (cache / "video").iterdir() if p.name.endswith(".partial")]
    assert len(partial) == 1 and len(list(partial[0].glob("frame_*.png"))) == 12
    assert not (partial[0] / "done.json").exists()
    # A frame damaged since it was journalled is written again; the others are reused.
    (partial[0] / "frame_000004.png").write_bytes(b"damaged")
    writes = _count_writes(monkeypatch)
    with caplog.at_level(logging.INFO):
        fs = open_video(small_video, every=2, cache_dir=cache)
    assert len(writes) == 30 - 11
    assert any("11 frames already written" in r.getMessage() for r in caplog.records)
    assert fs.names == reference.names
    assert [fs.content_hash(i) for i in range(len(fs))] == [
        reference.content_hash(i) for i in range(len(reference))
    ]
    assert fs.meta["decoded_frames"] == reference.meta["decoded_frames"]
    assert [p.name for p in (cache / "video").iterdir() if not p.name.endswith(".lock")] == [
        fs.meta["frames_dir"].name
    ]
    assert not (fs.meta["frames_dir"] / "journal.jsonl").exists()
    writes.clear()
    open_video(small_video, every=2, cache_dir=cache)
    assert writes == []  # complete: reused without decoding


def test_a_journal_line_cut_short_is_ignored(monkeypatch, small_video, tmp_path):
    cache = tmp_path / "cache"
    with monkeypatch.context() as m:
        _count_writes(m, fail_after=5)
        with pytest.raises(_Interrupt):
            open_video(small_video, max_frames=10, cache_dir=cache)
    (partial,) = (p for p in (cache / "video").iterdir() if p.name.endswith(".partial"))
    journal = partial / "journal.jsonl"
    journal.write_text(journal.read_text()[:-20])  # the last line is cut mid-way
    writes = _count_writes(monkeypatch)
    fs = open_video(small_video, max_frames=10, cache_dir=cache)
    assert len(fs) == 10 and len(writes) == 10 - 4
    for i in range(len(fs)):
        assert abs(_level(fs.load(i)) - 4 * fs.records[i].frame_number) < 4


def test_an_abandoned_private_extraction_folder_is_removed(small_video, tmp_path):
    import os

    from conmax3d.cache import STALE_TMP_S
    from conmax3d.sources.video_folder import remove_abandoned

    base = tmp_path / "video"
    old, fresh = base / ".abc_1.tmp-old", base / ".abc_1.tmp-new"
    other = base / ".xyz_2.tmp-old"  # another video's: not this call's business
    for d in (old, fresh, other):
        d.mkdir(parents=True)
        (d / "frame_000000.png").write_bytes(b"x")
    long_ago = os.stat(old).st_mtime - STALE_TMP_S - 10
    os.utime(old, (long_ago, long_ago))
    os.utime(other, (long_ago, long_ago))
    remove_abandoned(base, "abc_1")
    assert not old.exists() and fresh.exists() and other.exists()

"""A video file as a :class:`~conmax3d.sources.base.FrameSet` (kind ``"video"``), with PyAV.

The video is decoded as a stream (one frame in memory at a time). Frames are pre-sampled,
rotated upright, resized to the working size and written as PNG files into the cache::

    <cache_dir>/video/<sha256 of the video>_<digest of the sampling parameters>/frame_%06d.png

with a ``done.json`` marker listing them, written last; a folder with its marker is reused
without decoding anything. Until then the frames go to ``.<same name>.partial/``, with a
journal line (name, frame number, timestamp, SHA-256) appended after each frame is written:
an extraction that was interrupted (Ctrl-C, a killed job) resumes from the frames whose
files still match their journalled hash, decoding the stream again but encoding and writing
only the frames that are missing. One process at a time extracts into the partial folder
(a lock file); another one extracting the same video meanwhile uses a private folder.

The number in a file name is the frame's index in the decoded stream (presentation order),
so names stay meaningful for any sampling.

Pre-sampling (at most one of ``every`` and ``fps``; neither means every frame):

* ``every=N`` keeps stream frames ``0, N, 2N, ...``.
* ``fps=F`` keeps the first frame of each ``1/F``-second slot of presentation time (so a
  variable-frame-rate phone clip is sampled evenly in time); ``F`` above the video's rate
  keeps every frame.
* ``max_frames=M`` then caps the count. When the container tells the frame count or the
  duration, ``M`` candidates are spread evenly over the whole clip; if that estimate is too
  high the result has fewer than ``M`` frames, if too low the tail is not covered. Without any
  estimate, the first ``M`` candidates are kept (and a warning says so).

Rotation metadata (the display matrix of phone videos, ``VideoFrame.rotation``) is applied,
so frames are upright as a player shows them. A truncated or corrupt video yields the frames
that decode, with a warning; a file with no decodable frame is an
:class:`~conmax3d.errors.InputError`.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np

from conmax3d.cache import default_cache_dir, key_digest
from conmax3d.errors import InputError, UsageError, check_float, check_int
from conmax3d.progress import ProgressCallback, no_progress
from conmax3d.registry import SOURCES
from conmax3d.sources.base import FrameRecord, FrameSet, file_sha256
from conmax3d.sources.imageio import read_rgb
from conmax3d.sources.images import check_long_side, target_size
from conmax3d.sources.video_folder import (
    EXTRACT_VERSION,
    JOURNAL,
    load_done,
    load_journal,
    partial_folder,
    publish,
    remove_abandoned,
)

log = logging.getLogger(__name__)

#: File suffixes recognised as video without opening the file.
VIDEO_EXTENSIONS: frozenset[str] = frozenset({".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v"})

_RECORD_FIELDS = ("name", "frame_number", "timestamp", "sha256")


def _sampling_key(
    long_side: int | None, every: int | None, fps: float | None, max_frames: int | None
) -> dict[str, Any]:
    return {
        "v": EXTRACT_VERSION,
        "long_side": long_side,
        "every": every,
        "fps": fps,
        "max_frames": max_frames,
    }


def _frame_set(video: Path, folder: Path, done: dict[str, Any]) -> FrameSet:
    records = [
        FrameRecord(
            name=r["name"],
            path=folder / r["name"],
            source_path=video,
            frame_number=int(r["frame_number"]),
            timestamp=float(r["timestamp"]),
        )
        for r in done["records"]
    ]
    meta = dict(done["meta"])
    meta["frames_dir"] = folder
    return FrameSet(
        kind="video",
        root=video,
        records=records,
        size=tuple(done["size"]),
        loader=read_rgb,
        meta=meta,
        _hashes={i: r["sha256"] for i, r in enumerate(done["records"])},
    )


def _estimate_frames(stream: Any, container: Any, rate: float | None) -> int | None:
    """Frame count from the header, else duration x rate, else None."""
    if stream.frames:
        return int(stream.frames)
    if rate:
        if stream.duration and stream.time_base:
            return max(1, round(float(stream.duration * stream.time_base) * rate))
        if container.duration:
            return max(1, round(container.duration / 1e6 * rate))
    return None


def _duration_s(stream: Any, container: Any) -> float | None:
    if stream.duration and stream.time_base:
        return float(stream.duration * stream.time_base)
    if container.duration:
        return container.duration / 1e6
    return None


def _upright(
    frame: Any, long_side: int | None, size: tuple[int, int] | None
) -> tuple[Any, tuple[int, int]]:
    """The decoded frame as an upright RGB PIL image at ``size`` (None: from ``long_side``)."""
    from PIL import Image

    # rotation is counter-clockwise degrees, the same sense as PIL's ROTATE_* transposes.
    turn = round(getattr(frame, "rotation", 0) or 0) % 360
    quarter = turn in (90, 270)
    w, h = frame.width, frame.height
    if size is None:
        size = target_size(*((h, w) if quarter else (w, h)), long_side)
    stored = (size[1], size[0]) if quarter else size
    if turn % 90 == 0 and stored != (w, h):
        # One swscale pass converts and resizes: about twice as fast as PIL for both.
        img = frame.reformat(
            width=stored[0], height=stored[1], format="rgb24", interpolation="LANCZOS"
        ).to_image()
    else:
        img = frame.to_image()
    turns = {
        90: Image.Transpose.ROTATE_90,
        180: Image.Transpose.ROTATE_180,
        270: Image.Transpose.ROTATE_270,
    }
    if turn in turns:
        img = img.transpose(turns[turn])
    elif turn:
        img = img.rotate(turn, expand=True)
    if img.size != size:
        img = img.resize(size, Image.Resampling.LANCZOS)
    return img, size


def _decode(container: Any, stream: Any) -> Iterator[Any]:
    """Decoded frames in order; stops with a warning at the first decoding error."""
    import av

    n = 0
    try:
        for frame in container.decode(stream):
            yield frame
            n += 1
    except (av.error.FFmpegError, OSError) as exc:
        log.warning("%s: decoding stopped after %d frames: %s", container.name, n, exc)


def _extract(
    video: Path,
    out: Path,
    *,
    long_side: int | None,
    every: int,
    fps: float | None,
    max_frames: int | None,
    progress: ProgressCallback,
    resume: dict[int, dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Decode ``video``, write the sampled frames into ``out``; return the ``done`` marker.

    Frames in ``resume`` (by stream frame number, from :func:`load_journal`) are already in
    ``out``: they are decoded but not written again. Each frame written is appended to the
    journal of ``out``.
    """
    import av

    resume = resume or {}

    try:
        container = av.open(str(video))
    except (av.error.FFmpegError, OSError) as exc:
        raise InputError(f"{video} cannot be opened as a video: {exc}") from None
    with container, ExitStack() as stack:
        if not container.streams.video:
            raise InputError(f"{video} has no video stream")
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        rate = float(stream.average_rate or stream.guessed_rate or 0) or None
        total = _estimate_frames(stream, container, rate)
        duration = _duration_s(stream, container)

        # Expected number of candidates, to spread max_frames over the whole clip.
        n_cand: int | None = None
        if fps is not None:
            if duration:
                # Slots 0.. that the last frame (at duration - 1/rate) still reaches.
                span = duration - (1.0 / rate if rate else 0.0)
                n_cand = math.floor(max(span, 0.0) * fps + 1e-6) + 1
                if total:
                    n_cand = min(n_cand, total)
        elif total:
            n_cand = -(-total // every)
        wanted: set[int] | None = None
        if max_frames is not None and n_cand is not None and n_cand > max_frames:
            wanted = {int(i) for i in np.round(np.linspace(0, n_cand - 1, max_frames))}
        elif max_frames is not None and n_cand is None:
            log.warning(
                "%s: frame count unknown; keeping the first %d sampled frames", video, max_frames
            )

        progress("video", 0, total or 0)
        journal = stack.enter_context(open(out / JOURNAL, "a"))
        records: list[dict[str, Any]] = []
        size: tuple[int, int] | None = None
        rotation = 0
        n_decoded = 0
        n_cand_seen = 0
        last_slot = -1
        t0: float | None = None
        last_t = 0.0
        reached_end = True
        for index, frame in enumerate(_decode(container, stream)):
            n_decoded = index + 1
            t = float(frame.time) if frame.time is not None else index / (rate or 1.0)
            last_t = t
            if t0 is None:
                t0 = t
            if fps is not None:
                slot = math.floor((t - t0) * fps + 1e-6)
                is_cand = slot > last_slot
                if is_cand:
                    last_slot = slot
            else:
                is_cand = index % every == 0
            if is_cand:
                keep = wanted is None or n_cand_seen in wanted
                n_cand_seen += 1
                if keep:
                    done_before = resume.get(index)
                    if done_before is not None:
                        if size is None:
                            rotation = int(done_before["rotation"])
                            size = (int(done_before["size"][0]), int(done_before["size"][1]))
                        records.append({k: done_before[k] for k in _RECORD_FIELDS})
                    else:
                        if size is None:
                            rotation = round(getattr(frame, "rotation", 0) or 0)
                        img, size = _upright(frame, long_side, size)
                        name = f"frame_{index:06d}.png"
                        img.save(out / name, compress_level=3)
                        record = {
                            "name": name,
                            "frame_number": index,
                            "timestamp": t,
                            "sha256": file_sha256(out / name),
                        }
                        records.append(record)
                        # After the file is complete: a journalled frame is a whole frame.
                        entry = {
                            **record,
                            "version": EXTRACT_VERSION,
                            "size": list(size),
                            "rotation": rotation,
                        }
                        journal.write(json.dumps(entry) + "\n")
                        journal.flush()
            if total and index % 16 == 0:
                progress("video", min(index, total), total)
            if max_frames is not None and len(records) >= max_frames:
                reached_end = False
                break
        progress("video", total or n_decoded, total or n_decoded)

    if not records or size is None:
        raise InputError(f"{video} has no decodable video frames")
    if reached_end and duration and rate:
        missing = duration - (last_t + 1.0 / rate)
        if missing > max(3.0 / rate, 0.02 * duration):
            log.warning(
                "%s: video ends early (frames decoded up to %.2f s of %.2f s); it may be truncated",
                video,
                last_t,
                duration,
            )
    meta = {
        "fps": rate,
        "rotation": rotation,
        "duration": duration,
        "decoded_frames": n_decoded,
        "stream_frames": total,
        "sampling": {"every": every, "fps": fps, "max_frames": max_frames},
    }
    return {"version": EXTRACT_VERSION, "size": list(size), "records": records, "meta": meta}


@SOURCES.register("video")
def open_video(
    path: str | Path,
    *,
    long_side: int | None = 504,
    every: int | None = None,
    fps: float | None = None,
    max_frames: int | None = None,
    cache_dir: str | Path | None = None,
    progress: ProgressCallback | None = None,
) -> FrameSet:
    """Open a video file, pre-sampling and extracting frames (see the module docstring).

    Args:
        path: The video file (never written to).
        long_side: Working resolution: long side in pixels (never upscaled); None: native.
        every: Keep every ``every``-th stream frame (>= 1).
        fps: Keep about ``fps`` frames per second of video (> 0); exclusive with ``every``.
        max_frames: Keep at most this many frames (>= 1), spread over the clip.
        cache_dir: Cache root for the extracted frames (default
            :func:`conmax3d.cache.default_cache_dir`).
        progress: Progress callback (stage ``"video"``).

    Returns:
        A frame set whose records are the extracted PNG files, named after their stream
        frame number, with ``frame_number`` and ``timestamp``; ``meta["fps"]`` is the
        video's frame rate.

    Raises:
        InputError: The file is not a readable video or no frame decodes.
        UsageError: Invalid sampling parameters.
    """
    long_side = check_long_side(long_side)
    if every is not None and fps is not None:
        raise UsageError(f"invalid every={every!r} and fps={fps!r}: expected at most one of them")
    every = 1 if every is None else check_int("every", every, low=1)
    fps = None if fps is None else check_float("fps", fps, low=0.0, low_open=True)
    max_frames = None if max_frames is None else check_int("max_frames", max_frames, low=1)
    video = Path(path)
    if not video.is_file():
        raise InputError(f"{video} is not a folder of images or a video file")
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    base = root / "video"
    digest = key_digest(_sampling_key(long_side, every, fps, max_frames))[:16]
    folder = base / f"{file_sha256(video)}_{digest}"
    done = load_done(folder)
    if done is not None:
        log.info("%s: reusing %d extracted frames in %s", video, len(done["records"]), folder)
        return _frame_set(video, folder, done)

    try:
        base.mkdir(parents=True, exist_ok=True)
        remove_abandoned(base, folder.name)
        with partial_folder(base, folder.name) as (tmp, resumable):
            resume = load_journal(tmp) if resumable else {}
            if resume:
                log.info(
                    "%s: resuming an interrupted extraction (%d frames already written)",
                    video,
                    len(resume),
                )
            done = publish(
                folder,
                tmp,
                resumable,
                lambda: _extract(
                    video,
                    tmp,
                    long_side=long_side,
                    every=every,
                    fps=fps,
                    max_frames=max_frames,
                    progress=progress or no_progress,
                    resume=resume,
                ),
            )
    except OSError as exc:
        raise InputError(
            f"cannot use the cache folder {root} for the video frames ({exc.strerror or exc}): "
            "give a writable folder as --cache"
        ) from None
    return _frame_set(video, folder, done)


def looks_like_video(path: Path) -> bool:
    """Whether ``path`` is a file that is (by suffix) or opens as (with PyAV) a video."""
    if not path.is_file():
        return False
    if path.suffix.lower() in VIDEO_EXTENSIONS:
        return True
    import av

    try:
        with av.open(str(path)) as c:
            fmt = c.format.name
            # ffmpeg also opens still images (image2, png_pipe, ...) and text (tty) as videos.
            still = fmt in ("image2", "tty") or fmt.endswith("_pipe")
            return bool(c.streams.video) and not still
    except (av.error.FFmpegError, OSError):
        return False

"""One entry point that recognises the input and opens it with the right source.

Detection order for ``kind=None``:

1. a file: a video (by suffix, :data:`~conmax3d.sources.video.VIDEO_EXTENSIONS`, or because
   PyAV opens it as one); a ``transforms*.json`` file opens as nerfstudio;
2. a folder with ``transforms*.json`` -> ``"nerfstudio"``;
3. a folder with a COLMAP model that has poses (``sparse/0/images.bin``) and an image
   folder -> ``"colmap"`` (preferred over LLFF poses when both exist);
4. a folder with ``poses_bounds.npy`` -> ``"llff"``;
5. a folder with ``sparse/0`` and an image folder -> ``"colmap"`` (frames without poses);
6. any other folder -> ``"images"``.

``every`` and ``max_frames`` also apply to the non-video sources, by keeping every
``every``-th frame and then at most ``max_frames`` frames spread evenly over the sequence;
``fps`` only applies to videos and ``downscale`` only to LLFF and COLMAP scenes.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from conmax3d.errors import InputError, UsageError, check_choice, check_float, check_int
from conmax3d.progress import ProgressCallback
from conmax3d.registry import SOURCES
from conmax3d.sources.base import FrameSet
from conmax3d.sources.images import check_long_side
from conmax3d.sources.scene import has_colmap_images, image_dirs, sparse_dir
from conmax3d.sources.video import looks_like_video


def detect_kind(path: Path) -> str:
    """The source kind of an existing ``path`` (see the module docstring).

    Raises:
        InputError: ``path`` is neither a folder nor a video file.
    """
    if path.is_file():
        if path.suffix.lower() == ".json" and path.name.startswith("transforms"):
            return "nerfstudio"
        if looks_like_video(path):
            return "video"
        raise InputError(f"{path} is not a folder of images or a video file")
    if not path.is_dir():
        raise InputError(f"{path} is not a folder of images or a video file")
    if any(path.glob("transforms*.json")):
        return "nerfstudio"
    sparse = sparse_dir(path)
    has_dirs = bool(image_dirs(path)) if sparse is not None else False
    if has_colmap_images(sparse) and has_dirs:
        return "colmap"
    if (path / "poses_bounds.npy").is_file():
        return "llff"
    if sparse is not None and has_dirs:
        return "colmap"
    return "images"


def thin(frames: FrameSet, *, every: int | None, max_frames: int | None) -> FrameSet:
    """Keep every ``every``-th frame, then at most ``max_frames`` spread evenly."""
    idx = list(range(0, len(frames), every or 1))
    if max_frames is not None and len(idx) > max_frames:
        pick = np.round(np.linspace(0, len(idx) - 1, max_frames)).astype(int)
        idx = [idx[i] for i in pick]
    if len(idx) == len(frames):
        return frames
    out = frames.subset(idx)
    out.meta["thinned_from"] = len(frames)
    return out


def open_source(
    path: str | os.PathLike[str],
    *,
    kind: str | None = None,
    long_side: int | None = 504,
    downscale: int | None = None,
    every: int | None = None,
    fps: float | None = None,
    max_frames: int | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    transforms: str | Path | None = None,
    progress: ProgressCallback | None = None,
) -> FrameSet:
    """Open a video, image folder or posed scene as a :class:`FrameSet`.

    Args:
        path: The input (never written to).
        kind: Force a source (a name in :data:`conmax3d.registry.SOURCES`); None detects it.
        long_side: Working resolution: long side in pixels (>= 16; frames are never
            upscaled); None keeps the native size.
        downscale: LLFF / COLMAP: read ``images_<downscale>/``.
        every: Keep every ``every``-th frame (>= 1).
        fps: Video: keep about ``fps`` frames per second (> 0).
        max_frames: Keep at most this many frames (>= 1), spread evenly.
        cache_dir: Cache root (video frames are extracted there).
        transforms: nerfstudio: which json to read.
        progress: Progress callback.

    Raises:
        InputError: The path does not exist or is not a usable input.
        UsageError: A parameter is invalid or does not apply to this kind of input.
    """
    check_long_side(long_side)
    if every is not None:
        check_int("every", every, low=1)
    if fps is not None:
        check_float("fps", fps, low=0.0, low_open=True)
    if max_frames is not None:
        check_int("max_frames", max_frames, low=1)
    if downscale is not None:
        check_int("downscale", downscale, low=1)
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p} does not exist")
    if kind is None:
        kind = detect_kind(p)
    check_choice("kind", kind, SOURCES.names())

    if kind == "video":
        opener = SOURCES.get("video")
        return opener(
            p,
            long_side=long_side,
            every=every,
            fps=fps,
            max_frames=max_frames,
            cache_dir=cache_dir,
            progress=progress,
        )
    if fps is not None:
        raise UsageError(f"invalid fps={fps!r}: fps only applies to video input")
    kwargs: dict[str, Any] = {"long_side": long_side, "progress": progress}
    if downscale is not None:
        if kind not in ("llff", "colmap"):
            raise UsageError(
                f"invalid downscale={downscale!r}: it only applies to LLFF and COLMAP scenes"
            )
        kwargs["downscale"] = downscale
    if transforms is not None:
        if kind not in ("nerfstudio", "synthetic"):
            raise UsageError(
                f"invalid transforms={str(transforms)!r}: it only applies to nerfstudio scenes"
            )
        kwargs["transforms"] = transforms
    if kind == "synthetic":
        kwargs["cache_dir"] = cache_dir
    frames = SOURCES.get(kind)(p, **kwargs)
    return thin(frames, every=every, max_frames=max_frames)

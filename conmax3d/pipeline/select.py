"""The ``select()`` entry point: open a source, run a selector, return a :class:`Selection`."""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path
from typing import Any

from conmax3d.cache import Cache, default_cache_dir
from conmax3d.errors import InputError, UsageError, check_int
from conmax3d.outputs.selection import Selection
from conmax3d.progress import ProgressCallback, no_progress
from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import SelectContext, Selector
from conmax3d.sources.base import FrameSet

log = logging.getLogger(__name__)

#: Frames sampled from a video when no sampling option is given: enough for any k a
#: reconstruction uses, while a long 60 fps clip stays minutes, not hours, of work.
DEFAULT_VIDEO_FRAMES = 300


def select(
    source: str | os.PathLike[str] | FrameSet,
    k: int = 10,
    *,
    method: str | Selector = "conmax3d",
    params: dict[str, Any] | None = None,
    seed: int = 0,
    pool: list[int] | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    use_cache: bool = True,
    long_side: int = 504,
    downscale: int | None = None,
    every: int | None = None,
    fps: float | None = None,
    max_frames: int | None = None,
    progress: ProgressCallback = no_progress,
    executor: Any = None,
) -> Selection:
    """Select ``k`` frames of a video, image folder or scene for 3D reconstruction.

    Args:
        source: A folder of images, a video file, an LLFF / COLMAP / nerfstudio folder,
            or an already opened :class:`FrameSet`.
        k: Number of frames to select. More than the frames available selects them all
            (with a warning).
        method: Registered selector name (``conmax3d.registry.SELECTORS.names()``), or a
            selector instance (``ConMax3D(strata="order")``), which keeps its parameters
            typed end to end.
        params: The named selector's keyword parameters (not with an instance).
        seed: Seed of every random choice.
        pool: Indices that may be selected (default: all frames).
        cache_dir: Cache folder (default :func:`conmax3d.cache.default_cache_dir`).
        use_cache: False disables the on-disk cache.
        long_side: Working resolution (long side in pixels).
        downscale: LLFF: use ``images_<downscale>``.
        every, fps, max_frames: Video pre-sampling (none given: at most
            ``DEFAULT_VIDEO_FRAMES`` frames, evenly spread over the clip).
        progress: Progress callback.
        executor: Where per-frame work runs: an executor (:mod:`conmax3d.parallel`), a
            registered name (``"local"``, ``"ray"``), or None for ``local`` with one
            worker per core. The picks do not depend on it.

    Returns:
        The :class:`Selection`; call ``.save(out_dir)`` to write it.

    Example:
        >>> import conmax3d
        >>> sel = conmax3d.select("scene/images", k=20)  # doctest: +SKIP
        >>> sel.save("runs/scene")  # doctest: +SKIP
    """
    k = check_int("k", k, low=1)
    seed = check_int("seed", seed, low=0)
    from conmax3d.sources import detect_kind, open_source
    from conmax3d.sources.imageio import remember_verified

    if isinstance(method, str):
        selector = SELECTORS.create(method, **(params or {}))
    elif params:
        raise UsageError("give params with a selector name, not with a selector instance")
    else:
        selector = method
    t_start = time.perf_counter()
    cache_root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    if isinstance(source, FrameSet):
        frames = source
    else:
        if (
            every is None
            and fps is None
            and max_frames is None
            and Path(source).is_file()
            and detect_kind(Path(source)) == "video"
        ):
            max_frames = DEFAULT_VIDEO_FRAMES
            log.info(
                "video: sampling at most %d frames evenly (use --every, --fps or "
                "--max-frames to choose)",
                max_frames,
            )
        with remember_verified(cache_root if use_cache else None):
            frames = open_source(
                source,
                long_side=long_side,
                downscale=downscale,
                every=every,
                fps=fps,
                max_frames=max_frames,
                cache_dir=cache_root,
                progress=progress,
            )
    t_open = time.perf_counter() - t_start
    skipped = frames.meta.get("skipped") or []
    warnings = (
        [f"skipped frames that are missing or unreadable: {', '.join(skipped)}"] if skipped else []
    )
    n_pool = len(pool) if pool is not None else len(frames)
    if n_pool == 0:
        raise InputError(f"{frames.root}: no usable frames")
    if frames.meta.get("skipped") and k > n_pool:
        raise InputError(
            f"{frames.root}: only {n_pool} usable frames remain after skipping "
            f"{len(frames.meta['skipped'])} unreadable ones, fewer than k={k}"
        )
    if k > n_pool:
        msg = f"k={k} exceeds the {n_pool} frames available: selecting all of them"
        log.warning(msg)
        warnings.append(msg)
    ctx = SelectContext(
        seed=seed,
        pool=pool,
        cache=Cache(cache_root) if use_cache else None,
        progress=progress,
        workdir=cache_root / "work",
        executor=executor,
    )
    result = selector.select(frames, min(k, n_pool), ctx)
    result.params = {**result.params, "seed": seed}
    for w in result.warnings:
        log.warning(w)
    timings = {"open": t_open, **result.timings, "total": time.perf_counter() - t_start}
    if ctx.cache is not None:
        result.stats.setdefault("cache_hits", ctx.cache.hits)
        result.stats.setdefault("cache_misses", ctx.cache.misses)
    return Selection(
        frames=frames,
        result=result,
        k_requested=k,
        seed=seed,
        pool=pool,
        timings=timings,
        warnings=warnings + result.warnings,
    )

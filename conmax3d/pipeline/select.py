"""The ``select()`` entry point: open a source, run a selector, return a :class:`Selection`."""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from conmax3d.cache import Cache, default_cache_dir
from conmax3d.errors import InputError, check_int
from conmax3d.progress import ProgressCallback, no_progress
from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import SelectContext, SelectionResult
from conmax3d.sources.base import FrameSet

log = logging.getLogger(__name__)

#: Frames sampled from a video when no sampling option is given: enough for any k a
#: reconstruction uses, while a long 60 fps clip stays minutes, not hours, of work.
DEFAULT_VIDEO_FRAMES = 300


@dataclass
class Selection:
    """A finished selection: the frames it was made from and the selector's result.

    Attributes:
        frames: The frame set (all input frames).
        result: What the selector returned.
        k_requested: The budget as asked (``len(result.picks)`` may be smaller).
        seed: The seed used.
        pool: Candidate indices, or None for all.
        timings: Seconds per stage, including opening the source, and ``total``.
        warnings: Messages for the user (source and selector).
    """

    frames: FrameSet
    result: SelectionResult
    k_requested: int
    seed: int = 0
    pool: list[int] | None = None
    timings: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    @property
    def indices(self) -> list[int]:
        """Selected frame indices in pick order."""
        return self.result.indices

    @property
    def names(self) -> list[str]:
        """Selected frame names in pick order."""
        return [self.frames.records[i].name for i in self.indices]

    def to_dict(self) -> dict[str, Any]:
        """The selection.json document (docs/selection-schema.md)."""
        from conmax3d.pipeline.outputs import selection_document

        return selection_document(self)

    def save(
        self, out: str | os.PathLike[str], *, link: bool = False, overwrite: bool = False
    ) -> Path:
        """Write selection.json, images/, image_list.txt and format extras into ``out``."""
        from conmax3d.pipeline.outputs import write_selection

        return write_selection(self, Path(out), link=link, overwrite=overwrite)


def select(
    source: str | os.PathLike[str] | FrameSet,
    k: int = 10,
    *,
    method: str = "conmax3d",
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
        method: Registered selector name (``conmax3d.registry.SELECTORS.names()``).
        params: The selector's keyword parameters.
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

    selector = SELECTORS.create(method, **(params or {}))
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

"""The ``select()`` entry point: open a source, run a selector, return a :class:`Selection`."""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path
from typing import Any

from conmax3d.cache import Cache, default_cache_dir
from conmax3d.coverage.views import AUTO_COVERAGE, AUTO_K_MAX, AUTO_K_MIN
from conmax3d.errors import InputError, UsageError, check_choice, check_float, check_int
from conmax3d.outputs.selection import Selection
from conmax3d.outputs.write import export_formats
from conmax3d.progress import ProgressCallback, no_progress
from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import Pick, SelectContext, SelectionResult, Selector
from conmax3d.sources.base import FrameSet

log = logging.getLogger(__name__)

#: Frames sampled from a video when no sampling option is given: enough for any k a
#: reconstruction uses, while a long 60 fps clip stays minutes, not hours, of work.
DEFAULT_VIDEO_FRAMES = 300


#: The selector that runs when none is named (CLI, library, `conmax3d list`).
DEFAULT_METHOD = "conmax3d"


def select(
    source: str | os.PathLike[str] | FrameSet,
    k: int | str = 10,
    *,
    coverage: float = AUTO_COVERAGE,
    k_min: int = AUTO_K_MIN,
    k_max: int = AUTO_K_MAX,
    registration: str = "off",
    margin: int | None = None,
    method: str | Selector = DEFAULT_METHOD,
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
    export: str | None = None,
    sfm: bool = False,
) -> Selection:
    """Select ``k`` frames of a video, image folder or scene for 3D reconstruction.

    Args:
        source: A folder of images, a video file, an LLFF / COLMAP / nerfstudio folder,
            or an already opened :class:`FrameSet`.
        k: Number of frames to select (more than the frames available selects them all,
            with a warning), or ``"auto"``: the smallest k whose view coverage
            (:mod:`conmax3d.coverage.views`, or the objective's curve for a selector
            without one) reaches ``coverage``, within ``[k_min, k_max]``.
        coverage, k_min, k_max: The ``k="auto"`` rule.
        registration: ``"off"``, ``"check"`` (sparse SfM on the picks; which would not
            register) or ``"ensure"`` (bridge those, :mod:`conmax3d.selectors.registration`).
        margin: ``"ensure"``: frames that may be added beyond k (default ``ceil(k / 4)``).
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
        export, sfm: What the selection will be saved with (``Selection.save``): checked
            against what the input can be exported as as soon as it is open, so that a
            format it cannot give is refused before any selection work, not after it.

    Returns:
        The :class:`Selection`; call ``.save(out_dir)`` to write it.

    Example:
        >>> import conmax3d
        >>> sel = conmax3d.select("scene/images", k=20)  # doctest: +SKIP
        >>> sel.save("runs/scene")  # doctest: +SKIP
    """
    auto = k == "auto"
    k_int = check_int("k_max", k_max, low=1) if auto else check_int("k", k, low=1)
    if auto:
        k_min = check_int("k_min", k_min, low=1, high=k_int)
        coverage = check_float("coverage", coverage, low=0.0, high=1.0)
    registration = check_choice("registration", registration, ("off", "check", "ensure"))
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
    export_formats(frames, export, sfm)
    skipped = frames.meta.get("skipped") or []
    warnings = (
        [f"skipped frames that are missing or unreadable: {', '.join(skipped)}"] if skipped else []
    )
    n_pool = len(pool) if pool is not None else len(frames)
    if n_pool == 0:
        raise InputError(f"{frames.root}: no usable frames")
    if frames.meta.get("skipped") and k_int > n_pool:
        raise InputError(
            f"{frames.root}: only {n_pool} usable frames remain after skipping "
            f"{len(frames.meta['skipped'])} unreadable ones, fewer than k={k_int}"
        )
    if auto:  # the bounds of the rule, not a request: no warning when the pool is smaller
        k_int, k_min = min(k_int, n_pool), min(k_min, n_pool)
    if k_int > n_pool:
        msg = f"k={k_int} exceeds the {n_pool} frames available: selecting all of them"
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
    result = selector.select(frames, min(k_int, n_pool), ctx)
    k_auto = None
    if auto:
        result, k_auto = _auto_k(selector, frames, ctx, result, coverage, k_min, k_int)
        k_int = k_auto["k"]
    result.params = {**result.params, "seed": seed}
    for w in result.warnings:
        log.warning(w)
    timings = {"open": t_open, **result.timings, "total": time.perf_counter() - t_start}
    if ctx.cache is not None:
        result.stats.setdefault("cache_hits", ctx.cache.hits)
        result.stats.setdefault("cache_misses", ctx.cache.misses)
    sel = Selection(
        frames=frames,
        result=result,
        k_requested=k_int,
        seed=seed,
        pool=pool,
        timings=timings,
        warnings=warnings + result.warnings,
        k_auto=k_auto,
    )
    if registration != "off":
        t0 = time.perf_counter()
        _register(sel, registration, margin, ctx, cache_root)
        total = sel.timings.pop("total") + time.perf_counter() - t0
        sel.timings.update(registration=time.perf_counter() - t0, total=total)
    return sel


def _auto_k(
    selector: Selector,
    frames: FrameSet,
    ctx: SelectContext,
    result: SelectionResult,
    coverage: float,
    k_min: int,
    k_max: int,
) -> tuple[SelectionResult, dict[str, Any]]:
    """The ``k="auto"`` rule on a selection made with ``k_max``; reselects with the k chosen."""
    from conmax3d.coverage.views import auto_k

    curve, name = result.view_curve, "view"
    if not curve:
        curve, name = result.curve, "objective"
    if not curve:
        raise UsageError(
            f"-k auto needs a selector with a coverage curve (conmax3d, pcm); "
            f"{result.method} has none: give a number"
        )
    rule = auto_k(curve, name=name, target=coverage, k_min=k_min, k_max=k_max)
    k, reached = rule.k, rule.reached
    if k != len(result.picks):
        first = result.timings
        result = selector.select(frames, k, ctx)  # cached features: only the greedy reruns
        # The rerun reads the features from the cache (its per-frame stages cost ~0): the
        # time of a stage is that of both passes, so that the first one's work is not lost.
        result.timings = {
            stage: first.get(stage, 0.0) + result.timings.get(stage, 0.0)
            for stage in {**first, **result.timings}
        }
    info = {
        "rule": rule.rule,
        "curve": name,
        "target": coverage,
        "k_min": k_min,
        "k_max": k_max,
        "k": k,
        "reached": reached,
        "values": [float(v) for v in curve[: max(k_max, k)]],
    }
    if not reached:
        result.warnings.append(
            f"-k auto: {name} coverage {coverage:g} is not reached within k_max={k_max}; "
            f"using k={k} (raise --k-max or lower --coverage)"
        )
    log.info("-k auto: k=%d (%s)", k, info["rule"])
    return result, info


def _register(
    sel: Selection, mode: str, margin: int | None, ctx: SelectContext, cache_root: Path
) -> None:
    """Check (and with ``"ensure"`` repair) that the picks register in one SfM model."""
    import math

    from conmax3d.selectors.registration import check_registration, ensure_registrable

    names = [r.name for r in sel.frames.records]
    workdir = (
        cache_root / "sfm" if ctx.cache is not None or ctx.workdir is None else ctx.workdir / "sfm"
    )
    picks = sel.indices
    if mode == "check":
        chk = check_registration(sel.frames, picks, workdir, progress=ctx.progress)
        sel.registration = {"mode": mode, "checks": [chk.to_dict(names)]}
        final = chk
    else:
        m = math.ceil(len(picks) / 4) if margin is None else check_int("margin", margin, low=0)
        pool = ctx.pool_indices(len(sel.frames))
        rep = ensure_registrable(sel.frames, picks, pool, workdir, margin=m, progress=ctx.progress)
        sel.registration = {
            "mode": mode,
            "margin": m,
            "budget": rep.budget,
            "added": [names[i] for i in rep.added],
            "swapped": [[names[a], names[b]] for a, b in rep.swapped],
            "checks": [c.to_dict(names) for c in rep.rounds],
        }
        final = rep.final
        if rep.added or rep.swapped:
            sel.result.picks = _repaired_picks(sel.result.picks, rep.picks)
    bad = [names[i] for i in final.unregistered]
    if bad:
        msg = (
            f"{len(bad)} of {len(final.picks)} picks would not register in one SfM model "
            f"(sparse pycolmap on the picks alone): {', '.join(bad)}"
        )
        if mode == "check":
            msg += "; --ensure-registrable bridges them"
        log.warning(msg)
        sel.warnings.append(msg)
    else:
        log.info("registration: all %d picks register in one model", len(final.picks))


def _repaired_picks(old: list[Pick], indices: list[int]) -> list[Pick]:
    """The picks for ``indices``: kept ones unchanged, bridges marked ``filled``."""
    by_index = {p.index: p for p in old}
    cov = old[-1].coverage if old else 0.0
    return [by_index.get(i) or Pick(index=i, gain=0.0, coverage=cov, filled=True) for i in indices]

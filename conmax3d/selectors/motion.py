"""The ``motion`` baseline: the sharpest frame of each of ``k`` equal-motion segments.

This is the approach of motion-spaced keyframe extractors such as AliceVision's
KeyframeSelection: image motion is accumulated along the capture and the capture is cut
where the accumulated motion crosses equal steps, so a stretch walked slowly (or a pause)
gets no more picks than a stretch walked fast. Here the motion between consecutive pool
frames (in input order) is the block phase-correlation estimate of
:mod:`conmax3d.features.motion` on grey thumbnails of ``thumb_side`` pixels. With
``M`` the cumulative motion of pool frame ``i`` and ``T`` the total, frame ``i`` belongs to
segment ``min(floor(k M_i / T), k - 1)``. When a single step spans a whole segment, some
segments are empty; then the segment with the largest motion extent is split at its
largest step (and, when no segment moves at all, the most populous one in half by count)
until there are ``min(k, len(pool))`` segments. In each segment the frame with the highest
variance of the Laplacian (:func:`conmax3d.selectors.sharpness.laplacian_variance`, at the
working resolution) is kept (ties: the lowest index). ``Pick.score`` is that sharpness.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from conmax3d.errors import check_int
from conmax3d.features.motion import grey_thumbnail, step_motion
from conmax3d.progress import track
from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import Pick, SelectContext, SelectionResult
from conmax3d.selectors.sharpness import laplacian_variance

if TYPE_CHECKING:
    from conmax3d.sources.base import FrameSet


def motion_segments(cumulative: np.ndarray, k: int) -> list[list[int]]:
    """Cut positions ``0..N-1`` into ``min(k, N)`` consecutive segments of equal motion.

    Args:
        cumulative: ``(N,)`` non-decreasing motion coordinate (0 at the first position).
        k: Number of segments wanted.

    Returns:
        Consecutive, non-empty position lists covering ``0..N-1`` (see the module docstring
        for how empty segments are replaced).
    """
    m = np.asarray(cumulative, dtype=np.float64)
    n = len(m)
    k = min(k, n)
    if k <= 0:
        return []
    total = float(m[-1] - m[0])
    if total > 0:
        seg = np.minimum(np.floor(k * (m - m[0]) / total), k - 1).astype(int)
    else:
        seg = np.zeros(n, dtype=int)
    segments = [list(map(int, np.flatnonzero(seg == s))) for s in range(k)]
    segments = [s for s in segments if s]
    while len(segments) < k:
        extent = [m[s[-1]] - m[s[0]] for s in segments]
        j = int(np.argmax(extent))
        s = segments[j]
        if extent[j] > 0:
            cut = int(np.argmax(np.diff(m[s]))) + 1  # split at the largest step
        else:
            j = int(np.argmax([len(x) for x in segments]))
            s = segments[j]
            cut = len(s) // 2
        segments[j : j + 1] = [s[:cut], s[cut:]]
    return segments


def segment_cores(
    coordinate: np.ndarray,
    segments: list[list[int]],
    core: float,
    levels: np.ndarray | None = None,
) -> np.ndarray:
    """Which positions lie in the middle ``core`` share of their segment's motion extent.

    A segment whose frames span ``[a, b]`` along ``coordinate`` keeps the frames within
    ``core * (b - a) / 2`` of ``(a + b) / 2``. With ``levels``, the middle keeps only its
    frames of its best level; when that is the lowest level (0) and the segment has better
    frames, the segment's frames of its best level are kept instead, wherever they lie. So
    a pick leaves the middle only to avoid a bad frame (quality below the first threshold,
    :data:`conmax3d.coverage.viewpoint.QUALITY_THRESHOLDS`), not for a slightly better one.
    When nothing is in the middle, the frame nearest the centre stays (ties: the lowest
    position), so every segment keeps a candidate.

    Args:
        coordinate: ``(N,)`` non-decreasing motion coordinate.
        segments: Consecutive position lists (:func:`motion_segments`).
        core: Share of each segment kept, in ``(0, 1]`` (1: every frame).
        levels: ``(N,)`` integer quality level of each position (higher is better), or
            None.

    Returns:
        ``(N,)`` bool mask.
    """
    m = np.asarray(coordinate, dtype=np.float64)
    keep = np.zeros(len(m), dtype=bool)
    for seg in segments:
        pos = np.asarray(seg, dtype=np.int64)
        a, b = m[pos[0]], m[pos[-1]]
        off = np.abs(m[pos] - (a + b) / 2)
        middle = off <= core * (b - a) / 2 + 1e-12 * max(1.0, abs(b))
        if levels is not None:
            lv = np.asarray(levels)[pos]
            inner = lv[middle].max() if middle.any() else -1
            if inner > 0 or inner == lv.max():
                middle &= lv == inner
            else:  # only the worst level in the middle: leave it for the segment's best
                middle = lv == lv.max()
            off = np.where(middle, off, np.inf)
        keep[pos[middle]] = True
        keep[pos[int(np.argmin(off))]] = True
    return keep


@SELECTORS.register("motion")
@dataclass
class MotionSelector:
    """Sharpest frame of each of ``k`` equal-image-motion segments (see the module docstring).

    Attributes:
        thumb_side: Long side, in pixels, of the grey thumbnails the motion is estimated on.
        grid: Cells per side of the local motion estimate.
    """

    name: str = "motion"
    thumb_side: int = 128
    grid: int = 3

    def __post_init__(self) -> None:
        check_int("thumb_side", self.thumb_side, low=16)
        check_int("grid", self.grid, low=1, high=8)

    def select(self, frames: FrameSet, k: int, ctx: SelectContext) -> SelectionResult:
        """Pick one frame from each of ``min(k, len(pool))`` equal-motion segments."""
        k = check_int("k", k, low=1)
        t0 = time.perf_counter()
        pool = ctx.pool_indices(len(frames))
        thumbs, sharp = [], []
        for i in track(pool, "motion", len(pool), ctx.progress):
            img = frames.load(i)
            thumbs.append(grey_thumbnail(img, self.thumb_side))
            sharp.append(laplacian_variance(img))
        t1 = time.perf_counter()
        motion = step_motion(np.stack(thumbs), self.grid) if thumbs else None
        cum = motion.cumulative if motion is not None else np.zeros(0)
        t2 = time.perf_counter()
        picks = []
        segments = motion_segments(cum, k)
        for s in segments:
            j = s[int(np.argmax([sharp[p] for p in s]))]
            picks.append(Pick(index=pool[j], score=float(sharp[j])))
        return SelectionResult(
            method=self.name,
            picks=picks,
            params={"thumb_side": self.thumb_side, "grid": self.grid},
            stats={
                "pool_size": len(pool),
                "total_motion": float(cum[-1]) if len(cum) else 0.0,
                "segment_sizes": [len(s) for s in segments],
            },
            artifacts={
                "cumulative_motion": cum,
                "sharpness": np.asarray(sharp, dtype=np.float64),
                "motion_index": np.array(pool, dtype=np.int32),
            },
            timings={"frames": t1 - t0, "motion": t2 - t1, "select": time.perf_counter() - t2},
        )

"""The ``thumbnail`` baseline: the most typical frame of each window (FFmpeg ``thumbnail``).

This is what ``ns-process-data video`` does through FFmpeg's ``thumbnail`` filter: the pool
(in input order) is cut into ``k`` consecutive windows of near-equal size; in each, every
frame's RGB histogram (3 x 256 bins of pixel counts) is compared with the window's mean
histogram by the sum of squared differences, and the frame closest to the mean is kept
(ties: the lowest index). ``Pick.score`` is that squared distance (lower is more typical).
In a two-frame window both frames are equally far from the mean, so the first is kept: with
``k >= n / 2`` the selection degenerates to every other frame (fern, 20 frames, k=10).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from conmax3d.progress import track
from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import Choice, Pick, SelectContext, SelectionResult, run_selector
from conmax3d.selectors.windows import even_windows

if TYPE_CHECKING:
    from conmax3d.sources.base import FrameSet


def rgb_histogram(image: np.ndarray) -> np.ndarray:
    """``(3, 256)`` per-channel pixel counts of a ``uint8 (H, W, 3)`` image."""
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError("expected a uint8 (H, W, 3) image")
    flat = img.reshape(-1, 3)
    return np.stack([np.bincount(flat[:, c], minlength=256) for c in range(3)]).astype(np.int64)


def most_typical(histograms: np.ndarray) -> tuple[int, np.ndarray]:
    """Position of the histogram nearest (sum of squared differences) the mean, and all distances.

    Args:
        histograms: ``(M, ...)`` one histogram per frame of the window.
    """
    h = np.asarray(histograms, dtype=np.float64).reshape(len(histograms), -1)
    d = ((h - h.mean(axis=0)) ** 2).sum(axis=1)
    return int(np.argmin(d)), d


@SELECTORS.register("thumbnail")
@dataclass
class ThumbnailSelector:
    """Most typical frame (RGB histogram nearest the window mean) per window."""

    name: str = "thumbnail"

    def select(self, frames: FrameSet, k: int, ctx: SelectContext) -> SelectionResult:
        """Pick one frame from each of ``min(k, len(pool))`` consecutive pool windows."""

        def choose(pool: list[int], k: int) -> Choice:
            t0 = time.perf_counter()
            hists = {
                i: rgb_histogram(frames.load(i))
                for i in track(pool, "histograms", len(pool), ctx.progress)
            }
            t_hist = time.perf_counter() - t0
            picks = []
            windows = even_windows(pool, k)
            for window in windows:
                j, d = most_typical(np.stack([hists[i] for i in window]))
                picks.append(Pick(index=window[j], score=float(d[j])))
            return Choice(
                picks,
                stats={"window_sizes": [len(w) for w in windows]},
                timings={"histograms": t_hist},
            )

        return run_selector(self.name, frames, k, ctx, choose)

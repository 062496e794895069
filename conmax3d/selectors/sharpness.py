"""The ``sharpness`` baseline: the sharpest frame of each window (variance of the Laplacian).

The sharp-frame extractors people use before COLMAP (sharp-frames' ``batched`` mode,
instant-ngp's ``sharpness``) score a frame by the variance of its Laplacian. Here the score
is computed on the luma (ITU-R BT.601 weights) of the frame at the working resolution, with
the 4-neighbour Laplacian of ``scipy.ndimage.laplace`` (reflected borders). The pool, in
input order, is cut into ``k`` consecutive windows of near-equal size and the highest-scoring
frame of each is kept (ties: the lowest index). ``Pick.score`` is the score.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from conmax3d.features.frame_quality import laplacian_variance
from conmax3d.progress import track
from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import Choice, Pick, SelectContext, SelectionResult, run_selector
from conmax3d.selectors.windows import even_windows

if TYPE_CHECKING:
    from conmax3d.sources.base import FrameSet


@SELECTORS.register("sharpness")
@dataclass
class SharpnessSelector:
    """Sharpest frame (variance of the Laplacian) of each consecutive window."""

    name: str = "sharpness"

    def select(self, frames: FrameSet, k: int, ctx: SelectContext) -> SelectionResult:
        """Pick one frame from each of ``min(k, len(pool))`` consecutive pool windows."""

        def choose(pool: list[int], k: int) -> Choice:
            t0 = time.perf_counter()
            scores = {
                i: laplacian_variance(frames.load(i))
                for i in track(pool, "sharpness", len(pool), ctx.progress)
            }
            t_scores = time.perf_counter() - t0
            picks = []
            for window in even_windows(pool, k):
                s = np.array([scores[i] for i in window])
                j = int(np.argmax(s))
                picks.append(Pick(index=window[j], score=float(s[j])))
            return Choice(
                picks,
                stats={
                    "score_min": min(scores.values()) if scores else None,
                    "score_max": max(scores.values()) if scores else None,
                },
                artifacts={
                    "sharpness": np.array([scores[i] for i in pool]),
                    "sharpness_index": np.array(pool, dtype=np.int32),
                },
                timings={"scores": t_scores},
            )

        return run_selector(self.name, frames, k, ctx, choose)

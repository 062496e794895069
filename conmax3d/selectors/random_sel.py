"""The ``random`` baseline: ``k`` pool frames drawn uniformly without replacement.

The draw comes from ``ctx.rng()`` (``np.random.default_rng(ctx.seed)``), so a seed fixes it.
Picks are listed in draw order.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from conmax3d.errors import check_int
from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import Pick, SelectContext, SelectionResult

if TYPE_CHECKING:
    from conmax3d.sources.base import FrameSet


@SELECTORS.register("random")
@dataclass
class RandomSelector:
    """Uniform random choice without replacement, seeded by ``ctx.seed``."""

    name: str = "random"

    def select(self, frames: FrameSet, k: int, ctx: SelectContext) -> SelectionResult:
        """Draw ``min(k, len(pool))`` distinct pool frames."""
        k = check_int("k", k, low=1)
        t0 = time.perf_counter()
        pool = ctx.pool_indices(len(frames))
        m = min(k, len(pool))
        drawn = ctx.rng().choice(len(pool), size=m, replace=False) if m else np.zeros(0, int)
        picks = [Pick(index=pool[int(j)]) for j in drawn]
        return SelectionResult(
            method=self.name,
            picks=picks,
            params={"seed": ctx.seed},
            stats={"pool_size": len(pool)},
            timings={"select": time.perf_counter() - t0},
        )

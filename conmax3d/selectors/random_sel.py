"""The ``random`` baseline: ``k`` pool frames drawn uniformly without replacement.

The draw comes from ``ctx.rng()`` (``np.random.default_rng(ctx.seed)``), so a seed fixes it.
Picks are listed in draw order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import Choice, Pick, SelectContext, SelectionResult, run_selector

if TYPE_CHECKING:
    from conmax3d.sources.base import FrameSet


@SELECTORS.register("random")
@dataclass
class RandomSelector:
    """Uniform random choice without replacement, seeded by ``ctx.seed``."""

    name: str = "random"

    def select(self, frames: FrameSet, k: int, ctx: SelectContext) -> SelectionResult:
        """Draw ``min(k, len(pool))`` distinct pool frames."""

        def choose(pool: list[int], k: int) -> Choice:
            m = min(k, len(pool))
            drawn = ctx.rng().choice(len(pool), size=m, replace=False) if m else np.zeros(0, int)
            return Choice([Pick(index=pool[int(j)]) for j in drawn], params={"seed": ctx.seed})

        return run_selector(self.name, frames, k, ctx, choose)

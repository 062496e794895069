"""The ``uniform`` baseline: evenly spaced frames over the input order.

Uniform temporal sampling is what most video-to-NeRF scripts do (``ffmpeg -vf fps=...``).
The positions are ``floor(linspace(0, n - 1, m) + 0.5)`` over the ``n`` pool frames in input
order, so with ``m >= 2`` both the first and the last pool frame are picked; a single pick is
the middle frame.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

from conmax3d.errors import check_int
from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import Pick, SelectContext, SelectionResult
from conmax3d.selectors.windows import evenly_spaced

if TYPE_CHECKING:
    from conmax3d.sources.base import FrameSet


@SELECTORS.register("uniform")
@dataclass
class UniformSelector:
    """Evenly spaced frames over the pool's input order (see the module docstring)."""

    name: str = "uniform"

    def select(self, frames: FrameSet, k: int, ctx: SelectContext) -> SelectionResult:
        """Pick ``min(k, len(pool))`` evenly spaced pool frames, in input order."""
        k = check_int("k", k, low=1)
        t0 = time.perf_counter()
        pool = ctx.pool_indices(len(frames))
        picks = [Pick(index=pool[p]) for p in evenly_spaced(len(pool), k)]
        return SelectionResult(
            method=self.name,
            picks=picks,
            params={},
            stats={"pool_size": len(pool)},
            timings={"select": time.perf_counter() - t0},
        )

"""The ``uniform`` baseline: evenly spaced frames over the input order, and window helpers.

Uniform temporal sampling is what most video-to-NeRF scripts do (``ffmpeg -vf fps=...``).
The positions are ``floor(linspace(0, n - 1, m) + 0.5)`` over the ``n`` pool frames in input
order, so with ``m >= 2`` both the first and the last pool frame are picked; a single pick is
the middle frame. The windows helper is shared by the per-window baselines (``thumbnail``,
``sharpness``).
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


def evenly_spaced(n: int, m: int) -> list[int]:
    """``m`` distinct positions in ``[0, n)``, evenly spaced, both ends included when ``m >= 2``.

    Args:
        n: Number of positions to choose from.
        m: How many to choose (clipped to ``n``).

    Returns:
        Increasing positions; ``[round((n - 1) / 2)]`` when ``m == 1``.
    """
    m = min(m, n)
    if m <= 0:
        return []
    if m == 1:
        return [int(np.floor((n - 1) / 2 + 0.5))]
    # Spacing (n-1)/(m-1) >= 1 and floor(x + 0.5) is monotone, so the positions are distinct.
    return [int(p) for p in np.floor(np.linspace(0, n - 1, m) + 0.5)]


def even_windows(pool: list[int], m: int) -> list[list[int]]:
    """Split ``pool`` (in order) into ``min(m, len(pool))`` consecutive windows.

    Window sizes differ by at most one; the larger windows come first (``np.array_split``).
    """
    m = min(m, len(pool))
    if m <= 0:
        return []
    return [[int(i) for i in w] for w in np.array_split(np.asarray(pool, dtype=int), m)]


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

"""The ``uniform`` baseline: evenly spaced frames over the input order.

Uniform temporal sampling is what most video-to-NeRF scripts do (``ffmpeg -vf fps=...``).
The positions are ``floor(linspace(0, n - 1, m) + 0.5)`` over the ``n`` pool frames in input
order, so with ``m >= 2`` both the first and the last pool frame are picked; a single pick is
the middle frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import Choice, Pick, SelectContext, SelectionResult, run_selector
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
        return run_selector(
            self.name,
            frames,
            k,
            ctx,
            lambda pool, k: Choice([Pick(index=pool[p]) for p in evenly_spaced(len(pool), k)]),
        )

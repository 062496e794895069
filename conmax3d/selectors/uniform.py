"""The ``uniform`` baseline: evenly spaced frames over the input order.

Uniform temporal sampling is what most video-to-NeRF scripts do (``ffmpeg -vf fps=...``).
The positions are ``floor(linspace(0, n - 1, m) + 0.5)`` over the ``n`` pool frames in input
order, so with ``m >= 2`` both the first and the last pool frame are picked; a single pick is
the middle frame. With ``anchor = "centres"`` they are the middles of ``m`` equal parts of
the pool instead (:func:`conmax3d.selectors.windows.centred_spaced`): as evenly spaced, but
another set of frames, which measures how much a benchmark cell moves with the choice of
equally spaced frames alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from conmax3d.errors import check_choice
from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import Choice, Pick, SelectContext, SelectionResult, run_selector
from conmax3d.selectors.windows import centred_spaced, evenly_spaced

ANCHORS = ("ends", "centres")

if TYPE_CHECKING:
    from conmax3d.sources.base import FrameSet


@SELECTORS.register("uniform")
@dataclass
class UniformSelector:
    """Evenly spaced frames over the pool's input order (see the module docstring).

    Attributes:
        anchor: ``"ends"``: the first and last pool frames and every ``(n - 1) / (k - 1)``
            between; ``"centres"``: the middles of ``k`` equal parts of the pool.
    """

    anchor: str = "ends"
    name: str = field(default="uniform", init=False)

    def __post_init__(self) -> None:
        check_choice("anchor", self.anchor, ANCHORS)

    def select(self, frames: FrameSet, k: int, ctx: SelectContext) -> SelectionResult:
        """Pick ``min(k, len(pool))`` evenly spaced pool frames, in input order."""
        spaced = evenly_spaced if self.anchor == "ends" else centred_spaced
        return run_selector(
            self.name,
            frames,
            k,
            ctx,
            lambda pool, k: Choice([Pick(index=pool[p]) for p in spaced(len(pool), k)]),
        )

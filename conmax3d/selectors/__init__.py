"""Frame selectors: ConMax3D and the baselines, all behind one Protocol."""

from conmax3d.selectors import conmax3d_concepts  # noqa: F401  (registers "conmax3d-concepts")
from conmax3d.selectors.base import Pick, SelectContext, SelectionResult, Selector
from conmax3d.selectors.greedy import GreedyStep, greedy_lazy, greedy_naive

__all__ = [
    "GreedyStep",
    "Pick",
    "SelectContext",
    "SelectionResult",
    "Selector",
    "greedy_lazy",
    "greedy_naive",
]

# The default "conmax3d" and the baselines (each module registers its selector; heavy imports
# stay inside functions).
from conmax3d.selectors import (  # noqa: F401
    conmax3d,
    fvs,
    motion,
    pcm,
    random_sel,
    sharpness,
    thumbnail,
    uniform,
)

"""The selector role: one signature for ConMax3D and every baseline.

A selector is a small config object (a dataclass) with a ``name`` and a
``select(frames, k, ctx)`` method. Everything a selector may need besides the frames and
the budget travels in :class:`SelectContext`; a selector ignores what it does not use.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from conmax3d.errors import check_int
from conmax3d.progress import ProgressCallback, no_progress

if TYPE_CHECKING:
    from conmax3d.cache import Cache
    from conmax3d.sources.base import FrameSet


@dataclass
class SelectContext:
    """Inputs shared by every selector.

    Attributes:
        seed: Seed of every random choice (``np.random.default_rng(seed)``).
        pool: Frame indices that may be picked (None: all). Selectors still may look at
            every frame (e.g. to build concepts), but only pick from the pool.
        cache: On-disk cache of per-frame work (masks, embeddings, SfM), or None.
        progress: Progress callback; only the CLI turns it into bars.
        workdir: Scratch folder the selector may write to (e.g. an SfM workspace).
        executor: Where per-frame work runs (:mod:`conmax3d.parallel`; None: ``local``).
    """

    seed: int = 0
    pool: Sequence[int] | None = None
    cache: Cache | None = None
    progress: ProgressCallback = no_progress
    workdir: Path | None = None
    executor: Any = None

    def rng(self) -> np.random.Generator:
        return np.random.default_rng(self.seed)

    def pool_indices(self, n: int) -> list[int]:
        """The candidate indices, sorted, validated against ``n`` frames."""
        if self.pool is None:
            return list(range(n))
        pool = sorted({int(i) for i in self.pool})
        if pool and (pool[0] < 0 or pool[-1] >= n):
            raise ValueError(f"pool indices must lie in [0, {n})")
        return pool


@dataclass
class Pick:
    """One selected frame.

    Attributes:
        index: Index of the frame in the frame set.
        gain: The objective's marginal gain when picked (ConMax3D: U(S, i) in
            concept-pixels at the bitmap resolution; PCM: new 3D points), or None.
        coverage: Fraction of what the whole pool can cover, covered after this pick.
        new_concepts: Concepts this pick covers for the first time (ConMax3D).
        filled: True when the objective had nothing left to gain and the frame was chosen
            by the documented fill rule instead.
        score: Selector-specific score (sharpness, distance...), or None.
        term: Name of the objective term that gave this pick its largest gain (a
            selector with several named terms), or None.
        term_gains: The pick's weighted gain in each named term.
    """

    index: int
    gain: float | None = None
    coverage: float | None = None
    new_concepts: list[int] = field(default_factory=list)
    filled: bool = False
    score: float | None = None
    term: str | None = None
    term_gains: dict[str, float] = field(default_factory=dict)


@dataclass
class SelectionResult:
    """What a selector returns.

    Attributes:
        method: Registered name of the selector.
        picks: The selected frames, in pick order.
        params: The selector's parameters (for selection.json and the cache).
        stats: Summary numbers (ConMax3D: ``n_concepts``, ``outlier_fraction``...).
        timings: Seconds per stage.
        artifacts: Arrays the report reads (saved as ``artifacts/<method>.npz``).
        curve: Objective value (covered fraction) after each greedy step up to the whole
            pool, when the selector has a coverage objective.
        unit: What the objective counts (``Pick.gain``'s unit: ``"concept-pixels"``,
            ``"3D points"``), or None for a selector without an objective.
        view_curve: View coverage (:mod:`conmax3d.coverage.views`) after 1, 2, ... greedy
            picks over the pool, when the selector has frame descriptors: what ``-k auto``
            and the report's budget advice read, since it does not collapse with the concepts.
        warnings: Messages for the user (also logged).
    """

    method: str
    picks: list[Pick]
    params: dict[str, Any] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    artifacts: dict[str, np.ndarray] = field(default_factory=dict)
    curve: list[float] | None = None
    unit: str | None = None
    view_curve: list[float] | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def indices(self) -> list[int]:
        return [p.index for p in self.picks]


@dataclass
class Choice:
    """What a selector's choosing step returns to :func:`run_selector`.

    Attributes:
        picks: The picks, in pick order.
        params: Parameters for selection.json.
        stats: Summary numbers besides ``pool_size``.
        artifacts: Arrays for the report.
        timings: Seconds of named stages inside the step; the rest counts as ``select``.
    """

    picks: list[Pick]
    params: dict[str, Any] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)
    artifacts: dict[str, np.ndarray] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)


def run_selector(
    name: str,
    frames: FrameSet,
    k: int,
    ctx: SelectContext,
    choose: Callable[[list[int], int], Choice],
) -> SelectionResult:
    """The selector skeleton: check ``k``, resolve the pool, time ``choose``, build the result.

    Args:
        name: The selector's registered name.
        frames: The frame set.
        k: The budget (an integer >= 1).
        ctx: The context; its pool is resolved against ``frames``.
        choose: ``(pool, k) -> Choice``, the selector's own step.
    """
    k = check_int("k", k, low=1)
    t0 = time.perf_counter()
    pool = ctx.pool_indices(len(frames))
    c = choose(pool, k)
    total = time.perf_counter() - t0
    return SelectionResult(
        method=name,
        picks=c.picks,
        params=c.params,
        stats={"pool_size": len(pool), **c.stats},
        timings={**c.timings, "select": total - sum(c.timings.values())},
        artifacts=c.artifacts,
    )


@runtime_checkable
class Selector(Protocol):
    """Picks ``k`` frames of a frame set."""

    name: str

    def select(self, frames: FrameSet, k: int, ctx: SelectContext) -> SelectionResult:
        """Return at most ``min(k, len(pool))`` distinct picks, in pick order."""
        ...

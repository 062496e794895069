"""Benchmark reference points that use what a real selector never has.

These are not frame selectors for users: they exist so that the benchmark can say how
much any selector could gain under its protocol.

* ``oracle-kmedian``: greedy facility location (k-median) on the true camera centres of
  the pool. It knows the poses but not the test views: the best a pose-aware selector
  that spreads its picks evenly through space can be expected to do.
* ``oracle-test``: greedily places picks next to the held-out test cameras (the frames
  outside ``ctx.pool``), minimising the mean log distance from each test camera to its two
  nearest picks, the quantity that explains 63-91 % of the per-view PSNR variance in the
  benchmark (:mod:`conmax3d.bench.harness.proximity`). It knows the test views: an upper
  reference for any selector under the holdout protocol, never a method.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from conmax3d.bench.harness.proximity import EPS, view_distances
from conmax3d.errors import InputError, check_int
from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import Choice, Pick, SelectContext, SelectionResult, run_selector
from conmax3d.selectors.cameras import camera_centers

if TYPE_CHECKING:
    from conmax3d.sources.base import FrameSet


def camera_k_median(centers: np.ndarray, pool: Sequence[int], k: int) -> list[int]:
    """Greedy facility location on camera centres, over the pool frames.

    Minimises the sum over pool frames of the distance to the nearest pick; the first
    pick is the pool's medoid, ties go to the lowest pool position.

    Returns:
        ``min(k, len(pool))`` frame indices in pick order.
    """
    k = check_int("k", k, low=1)
    c = np.asarray(centers, dtype=np.float64)[list(pool)]
    d = np.linalg.norm(c[:, None] - c[None], axis=2)
    chosen: list[int] = []
    best = np.full(len(pool), np.inf)
    for _ in range(min(k, len(pool))):
        cost = np.minimum(best[:, None], d).sum(axis=0)
        cost[chosen] = np.inf
        j = int(np.argmin(cost))
        chosen.append(j)
        best = np.minimum(best, d[:, j])
    return [int(pool[j]) for j in chosen]


def held_out_greedy(
    centers: np.ndarray,
    pool: Sequence[int],
    test: Sequence[int],
    k: int,
    *,
    n_nearest: int = 2,
) -> tuple[list[int], list[float]]:
    """Greedy picks minimising the mean over test cameras of log(distance to picks).

    The distance of a test camera is the mean distance to its ``n_nearest`` nearest
    picks (fewer while fewer are picked), divided by the extent of all camera centres
    (:func:`conmax3d.bench.harness.proximity.view_distances`).

    Args:
        centers: ``(N, 3)`` camera centres of every frame.
        pool: Frames that may be picked.
        test: Test frames (at least one).
        k: Number of picks (clipped to the pool size).
        n_nearest: Nearest picks averaged per test camera.

    Returns:
        The picks in order and the objective after each.
    """
    k = check_int("k", k, low=1)
    check_int("n_nearest", n_nearest, low=1)
    pool = list(pool)
    if not len(test):
        raise ValueError("held_out_greedy needs at least one test frame")
    chosen: list[int] = []
    scores: list[float] = []
    for _ in range(min(k, len(pool))):
        best_i, best_v = -1, np.inf
        for i in pool:
            if i in chosen:
                continue
            d = view_distances(centers, [*chosen, i], test, n_nearest)
            v = float(np.log(d + EPS).mean())
            if v < best_v:  # strict: ties go to the lowest frame index
                best_i, best_v = i, v
        chosen.append(best_i)
        scores.append(best_v)
    return chosen, scores


@SELECTORS.register("oracle-kmedian")
@dataclass
class KMedianOracle:
    """Benchmark reference: camera k-median over the pool (uses poses; see the module)."""

    name: str = "oracle-kmedian"

    def select(self, frames: FrameSet, k: int, ctx: SelectContext) -> SelectionResult:
        check_int("k", k, low=1)
        centers = camera_centers(frames, self.name)

        def choose(pool: list[int], k: int) -> Choice:
            order = camera_k_median(centers, pool, k) if pool else []
            return Choice(
                [Pick(index=i) for i in order], artifacts={"centers": centers.astype(np.float32)}
            )

        return run_selector(self.name, frames, k, ctx, choose)


@SELECTORS.register("oracle-test")
@dataclass
class HeldOutOracle:
    """Benchmark reference: picks beside the held-out test cameras (see the module).

    Attributes:
        n_nearest: Nearest picks averaged per test camera (2, as in the proximity fit).
    """

    n_nearest: int = 2
    name: str = "oracle-test"

    def __post_init__(self) -> None:
        check_int("n_nearest", self.n_nearest, low=1)

    def select(self, frames: FrameSet, k: int, ctx: SelectContext) -> SelectionResult:
        check_int("k", k, low=1)
        centers = camera_centers(frames, self.name)

        def choose(pool: list[int], k: int) -> Choice:
            in_pool = set(pool)
            test = [i for i in range(len(frames)) if i not in in_pool]
            if not test:
                raise InputError(
                    "oracle-test needs held-out frames (a pool smaller than the frame set): "
                    "it is a benchmark reference, run it through `conmax3d bench`"
                )
            order, scores = (
                held_out_greedy(centers, pool, test, k, n_nearest=self.n_nearest)
                if pool
                else ([], [])
            )
            return Choice(
                [Pick(index=i, score=s) for i, s in zip(order, scores, strict=True)],
                params={"n_nearest": self.n_nearest},
                stats={"n_test": len(test)},
                artifacts={"centers": centers.astype(np.float32)},
            )

        return run_selector(self.name, frames, k, ctx, choose)

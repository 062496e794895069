"""The ``fvs`` baseline: farthest view sampling over camera centres (needs poses).

Farthest view sampling (as used by NeRF Director and as the FVS baseline of the ConMax3D
paper) starts from one frame and then repeatedly adds the pool frame whose minimum Euclidean
distance to the chosen camera centres is largest; ties go to the lowest frame index. The
first frame is, by default (``first="seed"``, as in the paper), a pool frame drawn with
``ctx.rng()``; ``first="centroid"`` starts instead from the frame nearest the centroid of
the pool's camera centres, which makes the selection independent of the seed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from conmax3d.errors import check_choice, check_int
from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import Choice, Pick, SelectContext, SelectionResult, run_selector
from conmax3d.selectors.cameras import camera_centers, no_poses_message

if TYPE_CHECKING:
    from conmax3d.sources.base import FrameSet


NO_POSES_MESSAGE = no_poses_message("fvs")


def farthest_view_sampling(
    centers: np.ndarray, k: int, first: int, candidates: Sequence[int] | None = None
) -> tuple[list[int], list[float]]:
    """Greedy max-min sampling of camera centres.

    Args:
        centers: ``(N, 3)`` camera centres.
        k: Number of frames to pick (clipped to the number of candidates).
        first: The first pick (must be a candidate).
        candidates: Frames that may be picked (default all), any order.

    Returns:
        The picked frame indices in order, and for each its distance to the frames chosen
        before it (``0.0`` for the first).
    """
    pts = np.asarray(centers, dtype=np.float64)
    cand = np.array(
        sorted({int(c) for c in (range(len(pts)) if candidates is None else candidates)}), dtype=int
    )
    if first not in set(cand.tolist()):
        raise ValueError(f"first frame {first} is not a candidate")
    m = min(k, cand.size)
    if m <= 0:
        return [], []
    order, dists = [int(first)], [0.0]
    dmin = np.linalg.norm(pts[cand] - pts[first], axis=1)
    dmin[cand == first] = -np.inf
    while len(order) < m:
        j = int(np.argmax(dmin))  # first maximum: candidates are sorted, so the lowest index
        order.append(int(cand[j]))
        dists.append(float(dmin[j]))
        dmin = np.minimum(dmin, np.linalg.norm(pts[cand] - pts[cand[j]], axis=1))
        dmin[np.isin(cand, order)] = -np.inf
    return order, dists


@SELECTORS.register("fvs")
@dataclass
class FVSSelector:
    """Farthest view sampling over camera centres (see the module docstring).

    Args:
        first: ``"seed"`` (a random pool frame, the paper's choice) or ``"centroid"`` (the
            pool frame nearest the centroid of the camera centres).
    """

    first: str = "seed"
    name: str = "fvs"

    def __post_init__(self) -> None:
        check_choice("first", self.first, ("seed", "centroid"))

    def select(self, frames: FrameSet, k: int, ctx: SelectContext) -> SelectionResult:
        """Pick ``min(k, len(pool))`` frames; ``Pick.score`` is the max-min distance."""
        check_int("k", k, low=1)
        centers = camera_centers(frames, self.name)

        def choose(pool: list[int], k: int) -> Choice:
            if not pool:
                order: list[int] = []
                dists: list[float] = []
            else:
                if self.first == "seed":
                    start = pool[int(ctx.rng().integers(len(pool)))]
                else:
                    c = centers[pool]
                    start = pool[int(np.argmin(np.linalg.norm(c - c.mean(axis=0), axis=1)))]
                order, dists = farthest_view_sampling(centers, k, start, pool)
            return Choice(
                [Pick(index=i, score=d) for i, d in zip(order, dists, strict=True)],
                params={"first": self.first, "seed": ctx.seed},
                stats={"first": order[0] if order else None},
                # The report draws the cameras in a top view from these.
                artifacts={"centers": centers.astype(np.float32)},
            )

        return run_selector(self.name, frames, k, ctx, choose)

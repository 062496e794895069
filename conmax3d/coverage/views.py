"""View coverage: how well k frames stand in for every frame, measured without the concepts.

The concept-pixel curve (:mod:`.coverage`) counts what the chosen frames cover *of the
concepts HDBSCAN found*. On a dense, uniform capture HDBSCAN may find only two or three
concepts, each seen by almost every frame; the curve then reaches 99% at k = 2 or 3 and says
nothing about how many views the scene needs (on the demo it said "k = 2 to 2"; on 706
frames of a video whose 300-frame sampling gave "k = 30", "k = 4 to 6").

View coverage asks instead: for what fraction of the pool's frames does some chosen frame
look alike? "Alike" is the normalised cross-correlation of grey thumbnails
(:func:`conmax3d.coverage.spread.appearance_descriptors`, a viewpoint proxy that falls as
the camera moves) reaching :data:`VIEW_SIMILARITY`. It is a coverage function over frames,
run greedily. Two properties make it a budget guide where the concept curve is not:

- it never looks at the concepts, so it cannot collapse with them;
- it is a *fraction of frames* under a fixed similarity, so sampling the same capture
  more densely (300 frames or every frame) leaves the k of each level about the same: a
  denser sampling adds frames that the same chosen frames already resemble.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: Two frames look alike (each stands in for the other) at this thumbnail NCC or above.
#: Chosen on Beer.mp4 (docs/design.md, "`-k auto` and the budget advice"): 95% view
#: coverage then needs about the k that reconstructions of such a clip use (20-40).
VIEW_SIMILARITY = 0.6

#: ``-k auto`` defaults: the coverage target and the bounds of k.
AUTO_COVERAGE = 0.95
AUTO_K_MIN = 3
AUTO_K_MAX = 60


def view_curve(
    desc: np.ndarray, pool: Sequence[int], similarity: float = VIEW_SIMILARITY
) -> tuple[list[int], list[float]]:
    """Greedy order over the ``pool`` frames and the view coverage after each pick.

    Args:
        desc: ``(N, D)`` zero-mean unit-norm frame descriptors (their dot product is the
            similarity), e.g. :func:`conmax3d.coverage.spread.appearance_descriptors`.
        pool: Candidate frame indices; coverage is the fraction of them represented.
        similarity: A frame is represented by a chosen frame this similar or more.

    Returns:
        ``(order, curve)``: frames in greedy order until every pool frame is represented
        (each frame represents itself, so the curve ends at 1.0), and the covered fraction
        after each.
    """
    idx = np.asarray(list(pool), dtype=np.int64)
    if idx.size == 0:
        return [], []
    x = np.asarray(desc, np.float64)[idx]
    alike = (x @ x.T) >= similarity - 1e-12
    np.fill_diagonal(alike, True)
    covered = np.zeros(idx.size, dtype=bool)
    order: list[int] = []
    curve: list[float] = []
    while not covered.all():
        gains = np.count_nonzero(alike & ~covered[:, None], axis=0)
        j = int(np.argmax(gains))  # ties: the lowest index, so the order is deterministic
        covered |= alike[:, j]
        order.append(int(idx[j]))
        curve.append(float(covered.mean()))
    return order, curve


def smallest_k(
    curve: Sequence[float] | np.ndarray, target: float, k_min: int, k_max: int
) -> tuple[int, bool]:
    """The smallest k whose ``curve`` value reaches ``target``, clipped to ``[k_min, k_max]``.

    The curve may stop early (at 1.0, once everything is covered); ``k_max`` is the caller's
    bound, at most the pool size.

    Returns:
        ``(k, reached)``: ``reached`` is False when no k up to ``k_max`` reaches the target
        (``k`` is then ``k_max``).
    """
    arr = np.asarray(curve, dtype=np.float64)
    hit = np.nonzero(arr[:k_max] >= target - 1e-12)[0]
    if hit.size == 0:
        return k_max, False
    return min(max(int(hit[0]) + 1, k_min), k_max), True


@dataclass(frozen=True)
class AutoK:
    """What the ``-k auto`` rule chose on one coverage curve.

    Attributes:
        k: The chosen k.
        reached: False when no k up to ``k_max`` reaches the target (``k`` is then ``k_max``).
        rule: The rule in words, for selection.json, the summary and the report.
    """

    k: int
    reached: bool
    rule: str


def auto_k(
    curve: Sequence[float] | np.ndarray,
    *,
    name: str = "view",
    target: float = AUTO_COVERAGE,
    k_min: int = AUTO_K_MIN,
    k_max: int = AUTO_K_MAX,
    pool: int | None = None,
) -> AutoK:
    """The ``-k auto`` rule: the smallest k whose ``name`` coverage reaches ``target``.

    The selection (:func:`conmax3d.pipeline.select`) and the report's budget advice both
    call this, so the report never recommends a k that ``-k auto`` would not choose.

    Args:
        curve: Covered fraction after 1, 2, ... picks.
        name: Which coverage the curve measures ("view", or "objective" for a selector
            without a view curve), for the rule's words.
        target: Coverage to reach.
        k_min, k_max: Bounds of k; ``k_max`` at most the pool size.
        pool: The pool's size, when the bounds are still to be clipped to it (as the
            selection clips them).
    """
    if pool is not None:
        top = max(pool, 1)
        k_min, k_max = min(k_min, top), min(k_max, top)
    k, reached = smallest_k(curve, target, k_min, k_max)
    rule = f"smallest k whose {name} coverage reaches {target:g}, within [{k_min}, {k_max}]"
    return AutoK(k, reached, rule)
